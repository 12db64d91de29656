#include "tools/pair_distance.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Dense>

#include "jobs/align/init.h"
#include "jobs/eval/metrics.h"

namespace fleetcal::tools {

double PredictedMotionLength(const PairMaps& maps, const Eigen::Matrix3d& i_from_j, double focal) {
  const size_t n = static_cast<size_t>(maps.width) * maps.height;
  std::vector<double> ratios;
  for (size_t k = 0; k < n; ++k)
    if (maps.valid_i[k] && maps.pts_i[3 * k + 2] > 0) ratios.push_back(maps.gt_z_i[k] / maps.pts_i[3 * k + 2]);
  std::vector<float> weights(n, 0.0f);
  bool any = false;
  for (size_t k = 0; k < n; ++k)
    if (maps.valid_j[k]) {
      weights[k] = maps.conf_j[k];
      any = any || weights[k] > 0;
    }
  if (ratios.empty() || !any) return std::numeric_limits<double>::quiet_NaN();
  const std::vector<double> points(maps.pts_j, maps.pts_j + 3 * n);
  const Eigen::Vector3d centre = align::CentreOfRays(i_from_j, focal, maps.width, maps.height, points, weights);
  return eval::Median(std::move(ratios)) * centre.norm();
}

MotionLengthSkill MeasureMotionLengthSkill(const std::vector<double>& predicted, const std::vector<double>& truth) {
  MotionLengthSkill s;
  std::vector<double> p, t;
  for (size_t k = 0; k < std::min(predicted.size(), truth.size()); ++k)
    if (std::isfinite(predicted[k]) && truth[k] > 0) {
      p.push_back(predicted[k]);
      t.push_back(truth[k]);
    }
  s.pairs = static_cast<int>(p.size());
  if (p.empty()) {
    s.error = s.guess_error = s.correlation = std::numeric_limits<double>::quiet_NaN();
    return s;
  }
  const double guess = eval::Median(t);
  double mp = 0, mt = 0;
  for (size_t k = 0; k < p.size(); ++k) {
    s.error += std::abs(p[k] / t[k] - 1);
    s.guess_error += std::abs(guess / t[k] - 1);
    mp += p[k];
    mt += t[k];
  }
  s.error /= s.pairs;
  s.guess_error /= s.pairs;
  mp /= s.pairs;
  mt /= s.pairs;
  double cpt = 0, cpp = 0, ctt = 0;
  for (size_t k = 0; k < p.size(); ++k) {
    cpt += (p[k] - mp) * (t[k] - mt);
    cpp += (p[k] - mp) * (p[k] - mp);
    ctt += (t[k] - mt) * (t[k] - mt);
  }
  // A constant prediction (or truth) has no correlation to speak of: 0.
  s.correlation = cpp > 0 && ctt > 0 ? cpt / std::sqrt(cpp * ctt) : 0.0;
  return s;
}

}  // namespace fleetcal::tools
