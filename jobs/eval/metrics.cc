#include "jobs/eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <string>

#include <Eigen/SVD>
#include <nanoflann.hpp>

namespace fleetcal::eval {
namespace {

bool Finite(const std::vector<Eigen::Vector3d>& v) {
  for (const auto& p : v)
    if (!p.allFinite()) return false;
  return true;
}

}  // namespace

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

double MedianOfFinite(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

namespace {

// nanoflann adaptor over the columns of a 3xN matrix.
struct CloudAdaptor {
  const Eigen::Matrix3Xd& pts;
  size_t kdtree_get_point_count() const { return static_cast<size_t>(pts.cols()); }
  double kdtree_get_pt(size_t idx, size_t dim) const { return pts(static_cast<Eigen::Index>(dim), static_cast<Eigen::Index>(idx)); }
  template <class BBox>
  bool kdtree_get_bbox(BBox&) const { return false; }
};
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, CloudAdaptor>,
                                                   CloudAdaptor, 3>;

// Distances from every column of `query` to its nearest column of `ref`.
std::vector<double> NearestDistances(const Eigen::Matrix3Xd& query, const Eigen::Matrix3Xd& ref) {
  CloudAdaptor adaptor{ref};
  KdTree tree(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  tree.buildIndex();
  std::vector<double> out(static_cast<size_t>(query.cols()));
  for (Eigen::Index k = 0; k < query.cols(); ++k) {
    size_t index = 0;
    double dist_sq = 0.0;
    nanoflann::KNNResultSet<double> result(1);
    result.init(&index, &dist_sq);
    const double q[3] = {query(0, k), query(1, k), query(2, k)};
    tree.findNeighbors(result, q, nanoflann::SearchParams());
    out[static_cast<size_t>(k)] = std::sqrt(dist_sq);
  }
  return out;
}

// Fills the along-track, cross-track and step-length figures of `r` from the
// aligned estimate and the truth (same sizes, at least 2).
void SplitAlongTrack(const std::vector<Eigen::Vector3d>& aligned, const std::vector<Eigen::Vector3d>& gt,
                     AteResult* r) {
  const double n = static_cast<double>(gt.size());
  const Eigen::Vector3d travel = gt.back() - gt.front();
  if (travel.norm() > 0) {
    const Eigen::Vector3d u = travel.normalized();
    double along = 0, cross = 0;
    for (size_t k = 0; k < gt.size(); ++k) {
      const Eigen::Vector3d d = aligned[k] - gt[k];
      const double a = d.dot(u);
      along += a * a / n;
      cross += (d - a * u).squaredNorm() / n;
    }
    r->along_rmse = std::sqrt(along);
    r->cross_rmse = std::sqrt(cross);
  } else {
    r->along_rmse = r->cross_rmse = std::nan("");
  }
  double sum = 0;
  int steps = 0;
  for (size_t k = 0; k + 1 < gt.size(); ++k) {
    const double truth = (gt[k + 1] - gt[k]).norm();
    if (truth <= 0) continue;
    sum += std::abs((aligned[k + 1] - aligned[k]).norm() / truth - 1);
    ++steps;
  }
  r->step_length_err = steps ? sum / steps : std::nan("");
}

}  // namespace

StatusOr<AteResult> ComputeAte(const std::vector<Eigen::Vector3d>& est, const std::vector<Eigen::Vector3d>& gt) {
  if (est.size() != gt.size())
    return InvalidArgument("ATE: " + std::to_string(est.size()) + " estimated vs " +
                           std::to_string(gt.size()) + " ground-truth cameras");
  if (est.size() < 2) return InvalidArgument("ATE needs at least 2 cameras");
  if (!Finite(est) || !Finite(gt)) return InvalidArgument("ATE: non-finite camera centre");
  const double n = static_cast<double>(est.size());
  Eigen::Vector3d mean_e = Eigen::Vector3d::Zero(), mean_g = Eigen::Vector3d::Zero();
  for (size_t k = 0; k < est.size(); ++k) {
    mean_e += est[k] / n;
    mean_g += gt[k] / n;
  }
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  double var_e = 0.0;
  for (size_t k = 0; k < est.size(); ++k) {
    cov += (gt[k] - mean_g) * (est[k] - mean_e).transpose() / n;
    var_e += (est[k] - mean_e).squaredNorm() / n;
  }
  AteResult r;
  if (var_e <= 1e-24) {
    // All estimated centres coincide: only a translation is determined.
    r.gt_from_est.scale = 1.0;
    r.gt_from_est.translation = mean_g - mean_e;
  } else {
    // Umeyama (1991); when the centres are collinear the roll about the line is
    // free and any roll is optimal, so the rank-1 case maps the lines directly.
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const Eigen::Vector3d sv = svd.singularValues();
    if (sv(1) > 1e-9 * std::max(sv(0), 1e-300)) {
      Eigen::Vector3d d(1, 1, 1);
      if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) d(2) = -1;
      r.gt_from_est.rotation = svd.matrixU() * d.asDiagonal() * svd.matrixV().transpose();
      r.gt_from_est.scale = sv.dot(d) / var_e;
    } else {
      r.gt_from_est.rotation =
          Eigen::Quaterniond::FromTwoVectors(svd.matrixV().col(0), svd.matrixU().col(0)).toRotationMatrix();
      r.gt_from_est.scale = sv(0) / var_e;
    }
    r.gt_from_est.translation = mean_g - r.gt_from_est.scale * r.gt_from_est.rotation * mean_e;
  }
  std::vector<Eigen::Vector3d> aligned;
  for (const auto& e : est) aligned.push_back(r.gt_from_est * e);
  double sq = 0.0;
  for (size_t k = 0; k < est.size(); ++k) sq += (aligned[k] - gt[k]).squaredNorm();
  r.rmse = std::sqrt(sq / n);
  SplitAlongTrack(aligned, gt, &r);
  return r;
}

StatusOr<AteResult> ComputeAteFromPoses(const std::vector<Eigen::Matrix4d>& est,
                                        const std::vector<Eigen::Matrix4d>& gt) {
  std::vector<Eigen::Vector3d> a, b;
  for (const auto& m : est) a.push_back(m.topRightCorner<3, 1>());
  for (const auto& m : gt) b.push_back(m.topRightCorner<3, 1>());
  return ComputeAte(a, b);
}

double CollapsedAte(const std::vector<Eigen::Vector3d>& c) {
  if (c.empty()) return std::nan("");
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& p : c) mean += p / double(c.size());
  double sq = 0;
  for (const auto& p : c) sq += (p - mean).squaredNorm() / double(c.size());
  return std::sqrt(sq);
}

StatusOr<double> MeanRelativeFocalError(const std::vector<double>& est, const std::vector<double>& gt) {
  if (est.size() != gt.size() || est.empty())
    return InvalidArgument("AFE: " + std::to_string(est.size()) + " estimated vs " +
                           std::to_string(gt.size()) + " ground-truth focals");
  double s = 0.0;
  for (size_t k = 0; k < est.size(); ++k) {
    if (!(gt[k] > 0.0) || !std::isfinite(est[k]) || !std::isfinite(gt[k]))
      return InvalidArgument("AFE: focal " + std::to_string(k) + " is non-finite or ground truth <= 0");
    s += std::abs(est[k] - gt[k]) / gt[k];
  }
  return s / static_cast<double>(est.size());
}

StatusOr<RotationErrorStats> RelativeRotationError(const std::vector<Eigen::Matrix4d>& est,
                                                   const std::vector<Eigen::Matrix4d>& gt) {
  if (est.size() != gt.size() || est.size() < 2)
    return InvalidArgument("relative rotation error needs >= 2 cameras on both sides");
  RotationErrorStats s;
  int count = 0;
  for (size_t a = 0; a < est.size(); ++a)
    for (size_t b = 0; b < est.size(); ++b) {
      if (a == b) continue;
      const Eigen::Matrix3d re = est[a].topLeftCorner<3, 3>().transpose() * est[b].topLeftCorner<3, 3>();
      const Eigen::Matrix3d rg = gt[a].topLeftCorner<3, 3>().transpose() * gt[b].topLeftCorner<3, 3>();
      const double deg = RotationAngleDeg(re, rg);
      if (!std::isfinite(deg)) return InvalidArgument("relative rotation error: non-finite rotation");
      s.mean_deg += deg;
      s.max_deg = std::max(s.max_deg, deg);
      ++count;
    }
  s.mean_deg /= count;
  return s;
}

StatusOr<double> PairwisePointError(const std::vector<float>& pred_i, const std::vector<float>& pred_j,
                                    const std::vector<float>& gt_i, const std::vector<float>& gt_j,
                                    const std::vector<uint8_t>& valid_i,
                                    const std::vector<uint8_t>& valid_j) {
  const size_t P = pred_i.size() / 3;
  if (pred_i.size() != 3 * P || pred_j.size() != 3 * P || gt_i.size() != 3 * P || gt_j.size() != 3 * P ||
      (!valid_i.empty() && valid_i.size() != P) || (!valid_j.empty() && valid_j.size() != P))
    return InvalidArgument("pairwise point error: mismatched point map sizes");
  const std::vector<float>* pred[2] = {&pred_i, &pred_j};
  const std::vector<float>* truth[2] = {&gt_i, &gt_j};
  const std::vector<uint8_t>* valid[2] = {&valid_i, &valid_j};
  auto point = [](const std::vector<float>& v, size_t k) {
    return Eigen::Vector3d(v[3 * k], v[3 * k + 1], v[3 * k + 2]);
  };
  // Eq. 12: z = mean distance of all valid points of the pair to the origin.
  double z = 0.0, z_gt = 0.0;
  size_t count = 0;
  for (int s = 0; s < 2; ++s)
    for (size_t k = 0; k < P; ++k) {
      if (!valid[s]->empty() && !(*valid[s])[k]) continue;
      const Eigen::Vector3d a = point(*pred[s], k), b = point(*truth[s], k);
      if (!a.allFinite() || !b.allFinite()) return InvalidArgument("pairwise point error: non-finite point");
      z += a.norm();
      z_gt += b.norm();
      ++count;
    }
  if (count == 0 || !(z > 0.0) || !(z_gt > 0.0))
    return InvalidArgument("pairwise point error: no valid pixel with non-zero extent");
  z /= count;
  z_gt /= count;
  double err = 0.0;  // Eq. 11
  for (int s = 0; s < 2; ++s)
    for (size_t k = 0; k < P; ++k) {
      if (!valid[s]->empty() && !(*valid[s])[k]) continue;
      err += (point(*pred[s], k) / z - point(*truth[s], k) / z_gt).norm();
    }
  return err / count;
}

StatusOr<AccuracyCompleteness> ComputeAccuracyCompleteness(const Eigen::Matrix3Xd& estimate,
                                                           const Eigen::Matrix3Xd& ground_truth) {
  if (estimate.cols() == 0 || ground_truth.cols() == 0)
    return InvalidArgument("accuracy/completeness: empty point cloud");
  if (!estimate.allFinite() || !ground_truth.allFinite())
    return InvalidArgument("accuracy/completeness: non-finite point");
  const std::vector<double> acc = NearestDistances(estimate, ground_truth);
  const std::vector<double> comp = NearestDistances(ground_truth, estimate);
  AccuracyCompleteness r;
  r.accuracy = std::accumulate(acc.begin(), acc.end(), 0.0) / acc.size();
  r.completeness = std::accumulate(comp.begin(), comp.end(), 0.0) / comp.size();
  r.accuracy_median = Median(acc);
  r.completeness_median = Median(comp);
  return r;
}

StatusOr<double> RocAuc(const std::vector<double>& scores, const std::vector<uint8_t>& labels) {
  if (scores.size() != labels.size()) return InvalidArgument("AUC: scores and labels differ in length");
  std::vector<size_t> order(scores.size());
  std::iota(order.begin(), order.end(), 0);
  for (double s : scores)
    if (std::isnan(s)) return InvalidArgument("AUC: NaN score");
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return scores[a] < scores[b]; });
  // Rank sum of the positives with average ranks for ties.
  double rank_sum = 0.0;
  size_t n_pos = 0;
  for (size_t k = 0; k < order.size();) {
    size_t end = k;
    while (end < order.size() && scores[order[end]] == scores[order[k]]) ++end;
    const double avg_rank = 0.5 * (static_cast<double>(k) + static_cast<double>(end - 1)) + 1.0;
    for (size_t q = k; q < end; ++q)
      if (labels[order[q]]) {
        rank_sum += avg_rank;
        ++n_pos;
      }
    k = end;
  }
  const size_t n_neg = scores.size() - n_pos;
  if (n_pos == 0 || n_neg == 0) return InvalidArgument("AUC needs both positives and negatives");
  const double np = static_cast<double>(n_pos), nn = static_cast<double>(n_neg);
  return (rank_sum - np * (np + 1.0) / 2.0) / (np * nn);
}

StatusOr<double> MedianRelativeDepthError(const std::vector<float>& depth, const std::vector<float>& gt,
                                          double scale) {
  if (depth.size() != gt.size()) return InvalidArgument("depth error: size mismatch");
  std::vector<double> rel;
  for (size_t k = 0; k < gt.size(); ++k)
    if (gt[k] > 0.0f && std::isfinite(gt[k]) && std::isfinite(depth[k]))
      rel.push_back(std::abs(scale * depth[k] - gt[k]) / gt[k]);
  if (rel.empty()) return InvalidArgument("depth error: no pixel with ground truth");
  return Median(rel);
}

}  // namespace fleetcal::eval
