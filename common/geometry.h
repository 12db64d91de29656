// Rigid and similarity transforms (Eigen, double) and their closed-form
// estimation from point correspondences (Umeyama 1991, weighted).
//
// Names say their frames: `world_from_cam` maps points in the camera frame to
// the world, so `world_from_cam * p_in_cam = p_in_world`. Cameras use OpenCV
// axes (x right, y down, z forward).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "common/status.h"

namespace fleetcal {

// Exponential / logarithm maps of SO(3) (axis-angle vectors, radians).
Eigen::Matrix3d ExpSO3(const Eigen::Vector3d& omega);
Eigen::Vector3d LogSO3(const Eigen::Matrix3d& rotation);
// Skew-symmetric matrix [v]x with [v]x * a = v x a.
Eigen::Matrix3d Skew(const Eigen::Vector3d& v);
// Angle of the rotation a^T b, in degrees.
double RotationAngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b);

// p -> scale * rotation * p + translation.
struct Sim3d {
  double scale = 1.0;
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const {
    return scale * (rotation * p) + translation;
  }
  Sim3d operator*(const Sim3d& other) const;  // this after other
  Sim3d Inverse() const;
  Eigen::Matrix4d ToMatrix() const;
  // From a 4x4 [sR t; 0 1]; the scale is the cube root of det(sR).
  static Sim3d FromMatrix(const Eigen::Matrix4d& m);
};

// p -> rotation * p + translation; world_from_cam etc.
struct Rigid3d {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Eigen::Vector3d operator*(const Eigen::Vector3d& p) const { return rotation * p + translation; }
  Rigid3d operator*(const Rigid3d& other) const;
  Rigid3d Inverse() const;
  Eigen::Matrix4d ToMatrix() const;
  // Takes the rotation part projected onto SO(3) (SVD), so slightly
  // non-orthogonal input (float round trips) is accepted.
  static Rigid3d FromMatrix(const Eigen::Matrix4d& m);
};

// Weighted first and second moments of correspondences src -> dst, from which
// the optimal similarity is closed form. Accumulating moments lets a solver
// fit thousands of transforms in one pass over the points.
struct CorrespondenceMoments {
  double sum_w = 0.0;
  Eigen::Vector3d sum_src = Eigen::Vector3d::Zero();
  Eigen::Vector3d sum_dst = Eigen::Vector3d::Zero();
  Eigen::Matrix3d sum_dst_src = Eigen::Matrix3d::Zero();  // sum w dst src^T
  double sum_src_sq = 0.0;                                // sum w |src|^2
  double sum_dst_sq = 0.0;                                // sum w |dst|^2

  void Add(const Eigen::Vector3d& src, const Eigen::Vector3d& dst, double w) {
    sum_w += w;
    sum_src += w * src;
    sum_dst += w * dst;
    sum_dst_src.noalias() += w * dst * src.transpose();
    sum_src_sq += w * src.squaredNorm();
    sum_dst_sq += w * dst.squaredNorm();
  }
  void Merge(const CorrespondenceMoments& o);
};

// Umeyama: argmin_{s,R,t} sum w |s R src + t - dst|^2 (s = 1 when !with_scale).
// Fails (InvalidArgument) on zero total weight or degenerate (collinear /
// coincident) source points.
StatusOr<Sim3d> SolveSim3FromMoments(const CorrespondenceMoments& m, bool with_scale = true);

// Convenience over point lists: src, dst are 3xN; weights empty (= all 1) or N.
StatusOr<Sim3d> EstimateSim3Umeyama(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                                    const Eigen::VectorXd& weights = Eigen::VectorXd(),
                                    bool with_scale = true);
// Procrustes: the rigid special case (scale fixed to 1).
StatusOr<Rigid3d> EstimateRigidProcrustes(const Eigen::Matrix3Xd& src, const Eigen::Matrix3Xd& dst,
                                          const Eigen::VectorXd& weights = Eigen::VectorXd());

}  // namespace fleetcal
