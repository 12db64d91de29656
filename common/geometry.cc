#include "common/geometry.h"

#include <algorithm>
#include <cmath>
#include <string>

#include <Eigen/SVD>

namespace fleetcal {

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return s;
}

Eigen::Matrix3d ExpSO3(const Eigen::Vector3d& omega) {
  const double theta = omega.norm();
  if (theta < 1e-12) return Eigen::Matrix3d::Identity() + Skew(omega);
  return Eigen::AngleAxisd(theta, omega / theta).toRotationMatrix();
}

Eigen::Vector3d LogSO3(const Eigen::Matrix3d& rotation) {
  Eigen::AngleAxisd aa(rotation);
  return aa.angle() * aa.axis();
}

double RotationAngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  const Eigen::Matrix3d d = a.transpose() * b;
  const double c = std::clamp((d.trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * 180.0 / M_PI;
}

Sim3d Sim3d::operator*(const Sim3d& o) const {
  Sim3d r;
  r.scale = scale * o.scale;
  r.rotation = rotation * o.rotation;
  r.translation = scale * (rotation * o.translation) + translation;
  return r;
}

Sim3d Sim3d::Inverse() const {
  Sim3d r;
  r.scale = 1.0 / scale;
  r.rotation = rotation.transpose();
  r.translation = -(r.scale * (r.rotation * translation));
  return r;
}

Eigen::Matrix4d Sim3d::ToMatrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = scale * rotation;
  m.topRightCorner<3, 1>() = translation;
  return m;
}

namespace {
Eigen::Matrix3d ProjectToSO3(const Eigen::Matrix3d& m) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) d(2, 2) = -1;
  return svd.matrixU() * d * svd.matrixV().transpose();
}
}  // namespace

Sim3d Sim3d::FromMatrix(const Eigen::Matrix4d& m) {
  Sim3d r;
  const Eigen::Matrix3d sr = m.topLeftCorner<3, 3>();
  r.scale = std::cbrt(sr.determinant());
  r.rotation = ProjectToSO3(sr / r.scale);
  r.translation = m.topRightCorner<3, 1>();
  return r;
}

Rigid3d Rigid3d::operator*(const Rigid3d& o) const {
  Rigid3d r;
  r.rotation = rotation * o.rotation;
  r.translation = rotation * o.translation + translation;
  return r;
}

Rigid3d Rigid3d::Inverse() const {
  Rigid3d r;
  r.rotation = rotation.transpose();
  r.translation = -(r.rotation * translation);
  return r;
}

Eigen::Matrix4d Rigid3d::ToMatrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = rotation;
  m.topRightCorner<3, 1>() = translation;
  return m;
}

Rigid3d Rigid3d::FromMatrix(const Eigen::Matrix4d& m) {
  Rigid3d r;
  r.rotation = ProjectToSO3(m.topLeftCorner<3, 3>());
  r.translation = m.topRightCorner<3, 1>();
  return r;
}

void CorrespondenceMoments::Merge(const CorrespondenceMoments& o) {
  sum_w += o.sum_w;
  sum_src += o.sum_src;
  sum_dst += o.sum_dst;
  sum_dst_src += o.sum_dst_src;
  sum_src_sq += o.sum_src_sq;
  sum_dst_sq += o.sum_dst_sq;
}

StatusOr<Sim3d> SolveSim3FromMoments(const CorrespondenceMoments& m, bool with_scale) {
  if (!(m.sum_w > 0.0) || !std::isfinite(m.sum_w))
    return InvalidArgument("similarity estimation: total correspondence weight is " +
                           std::to_string(m.sum_w) + " (need > 0)");
  const Eigen::Vector3d mean_src = m.sum_src / m.sum_w;
  const Eigen::Vector3d mean_dst = m.sum_dst / m.sum_w;
  // Umeyama (1991) Eq. 38-42 on weighted, centred moments.
  const Eigen::Matrix3d cov = m.sum_dst_src / m.sum_w - mean_dst * mean_src.transpose();
  const double var_src = m.sum_src_sq / m.sum_w - mean_src.squaredNorm();
  if (!cov.allFinite() || !std::isfinite(var_src))
    return InvalidArgument("similarity estimation: non-finite correspondences");
  const double scale_ref = std::max(1e-300, m.sum_src_sq / m.sum_w);
  if (var_src <= 1e-14 * scale_ref)
    return InvalidArgument("similarity estimation: source points coincide (zero spread)");
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Vector3d sv = svd.singularValues();
  if (sv(1) <= 1e-12 * std::max(sv(0), 1e-300))
    return InvalidArgument("similarity estimation: points are collinear, rotation undetermined");
  Eigen::Vector3d d(1, 1, 1);
  if (svd.matrixU().determinant() * svd.matrixV().determinant() < 0) d(2) = -1;
  Sim3d r;
  r.rotation = svd.matrixU() * d.asDiagonal() * svd.matrixV().transpose();
  r.scale = with_scale ? sv.dot(d) / var_src : 1.0;
  if (!(r.scale > 0.0))
    return InvalidArgument("similarity estimation: non-positive scale (reflected point sets?)");
  r.translation = mean_dst - r.scale * r.rotation * mean_src;
  return r;
}

StatusOr<Sim3d> EstimateSim3Umeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                                    const Eigen::VectorXd& weights, bool with_scale) {
  if (src.cols() != dst.cols())
    return InvalidArgument("Umeyama: " + std::to_string(src.cols()) + " source vs " +
                           std::to_string(dst.cols()) + " target points");
  if (weights.size() != 0 && weights.size() != src.cols())
    return InvalidArgument("Umeyama: " + std::to_string(weights.size()) + " weights for " +
                           std::to_string(src.cols()) + " points");
  if (src.cols() < 3) return InvalidArgument("Umeyama: need at least 3 correspondences");
  CorrespondenceMoments m;
  for (Eigen::Index k = 0; k < src.cols(); ++k) {
    const double w = weights.size() ? weights(k) : 1.0;
    if (!(w >= 0.0) || !std::isfinite(w)) return InvalidArgument("Umeyama: negative or non-finite weight");
    m.Add(src.col(k), dst.col(k), w);
  }
  return SolveSim3FromMoments(m, with_scale);
}

StatusOr<Rigid3d> EstimateRigidProcrustes(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                                          const Eigen::VectorXd& weights) {
  ASSIGN_OR_RETURN(Sim3d s, EstimateSim3Umeyama(src, dst, weights, /*with_scale=*/false));
  Rigid3d r;
  r.rotation = s.rotation;
  r.translation = s.translation;
  return r;
}

}  // namespace fleetcal
