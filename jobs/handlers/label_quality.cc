#include "jobs/handlers/label_quality.h"

#include <cmath>

#include <Eigen/Core>

namespace fleetcal::jobs {

namespace {

Eigen::Vector3d Point(const std::vector<float>& v, size_t k) {
  return Eigen::Vector3d(v[3 * k], v[3 * k + 1], v[3 * k + 2]);
}

// Eq. 12's z of one pair's point maps over the ground-truth pixels.
double MeanDistance(const std::vector<float>& a, const std::vector<float>& b, const std::vector<uint8_t>& va,
                    const std::vector<uint8_t>& vb) {
  double sum = 0;
  size_t n = 0;
  for (size_t k = 0; k < va.size(); ++k) {
    if (va[k]) sum += Point(a, k).norm(), ++n;
    if (vb[k]) sum += Point(b, k).norm(), ++n;
  }
  return n > 0 ? sum / n : 0.0;
}

}  // namespace

LabelQuality MeasureLabelQuality(const ViewSet& views, const align::AlignProblem& problem,
                                 const align::AlignResult& aligned,
                                 const std::vector<std::vector<uint8_t>>& selected_i,
                                 const std::vector<std::vector<uint8_t>>& selected_j) {
  double label_sum[2][2] = {}, pred_sum[2][2] = {}, count[2][2] = {};
  for (size_t e = 0; e < problem.edges.size(); ++e) {
    const auto& pred = problem.edges[e];
    const auto& pair = aligned.pairs[e];
    std::vector<float> gt[2];
    std::vector<uint8_t> valid[2];
    GtPointsInCam(views, pred.i, pred.i, &gt[0], &valid[0]);
    GtPointsInCam(views, pred.i, pred.j, &gt[1], &valid[1]);
    const std::vector<float>* label[2] = {&pair.label_i, &pair.label_j};
    const std::vector<float>* prediction[2] = {&pred.pts_i, &pred.pts_j};
    const std::vector<uint8_t>* selected[2] = {&selected_i[e], &selected_j[e]};
    const double z_gt = MeanDistance(gt[0], gt[1], valid[0], valid[1]);
    const double z_label = MeanDistance(*label[0], *label[1], valid[0], valid[1]);
    const double z_pred = MeanDistance(*prediction[0], *prediction[1], valid[0], valid[1]);
    if (!(z_gt > 0) || !(z_label > 0) || !(z_pred > 0)) continue;
    for (int view = 0; view < 2; ++view)
      for (size_t k = 0; k < valid[view].size(); ++k) {
        if (!valid[view][k]) continue;
        const Eigen::Vector3d truth = Point(gt[view], k) / z_gt;
        const double label_err = (Point(*label[view], k) / z_label - truth).norm();
        const double pred_err = (Point(*prediction[view], k) / z_pred - truth).norm();
        for (int mask = 0; mask < 2; ++mask) {
          if (mask == 1 && !(*selected[view])[k]) continue;
          label_sum[view][mask] += label_err;
          pred_sum[view][mask] += pred_err;
          count[view][mask] += 1;
        }
      }
  }
  LabelQuality q;
  for (int view = 0; view < 2; ++view)
    for (int mask = 0; mask < 2; ++mask) {
      const double n = count[view][mask];
      q.label_error[view][mask] = n > 0 ? label_sum[view][mask] / n : std::nan("");
      q.prediction_error[view][mask] = n > 0 ? pred_sum[view][mask] / n : std::nan("");
    }
  return q;
}

}  // namespace fleetcal::jobs
