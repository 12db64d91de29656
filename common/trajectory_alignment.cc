#include "common/trajectory_alignment.h"

#include <algorithm>
#include <string>

#include <Eigen/SVD>

namespace fleetcal {

StatusOr<Sim3d> AlignTrajectorySim3(const std::vector<Eigen::Vector3d>& est,
                                    const std::vector<Eigen::Vector3d>& gt) {
  if (est.size() != gt.size())
    return InvalidArgument("trajectory alignment: " + std::to_string(est.size()) +
                           " estimated vs " + std::to_string(gt.size()) + " ground-truth cameras");
  if (est.size() < 2) return InvalidArgument("trajectory alignment needs at least 2 cameras");
  CorrespondenceMoments m;
  for (size_t k = 0; k < est.size(); ++k) {
    if (!est[k].allFinite() || !gt[k].allFinite())
      return InvalidArgument("trajectory alignment: non-finite camera centre " + std::to_string(k));
    m.Add(est[k], gt[k], 1.0);
  }
  const Eigen::Vector3d mean_e = m.sum_src / m.sum_w, mean_g = m.sum_dst / m.sum_w;
  const Eigen::Matrix3d cov = m.sum_dst_src / m.sum_w - mean_g * mean_e.transpose();
  const double var_e = m.sum_src_sq / m.sum_w - mean_e.squaredNorm();
  Sim3d r;
  if (var_e <= 1e-24) {
    r.translation = mean_g - mean_e;
    return r;
  }
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d sv = svd.singularValues();
  if (sv(1) > 1e-9 * std::max(sv(0), 1e-300)) {
    return SolveSim3FromMoments(m, /*with_scale=*/true);
  }
  r.rotation = Eigen::Quaterniond::FromTwoVectors(svd.matrixV().col(0), svd.matrixU().col(0))
                   .toRotationMatrix();
  r.scale = sv(0) / var_e;
  r.translation = mean_g - r.scale * r.rotation * mean_e;
  return r;
}

}  // namespace fleetcal
