#include "jobs/align/benchmark_io.h"

#include <cstring>

#include "common/safetensors.h"

namespace fleetcal::align {
namespace {

StatusOr<std::vector<Eigen::Matrix4d>> ReadPoses(const SafetensorsFile& f, const std::string& name,
                                                 int n) {
  ASSIGN_OR_RETURN(std::vector<float> m, f.ReadF32(name, {n, 4, 4}));
  std::vector<Eigen::Matrix4d> out(n);
  for (int v = 0; v < n; ++v)
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) out[v](r, c) = m[16 * v + 4 * r + c];
  return out;
}

StatusOr<std::vector<uint8_t>> ReadU8(const SafetensorsFile& f, const std::string& name,
                                      const std::vector<int64_t>& shape) {
  ASSIGN_OR_RETURN(TensorView t, f.Get(name));
  if (t.dtype != DType::kU8 && t.dtype != DType::kBool)
    return InvalidArgument(f.path() + ": '" + name + "' is not U8");
  if (t.shape != shape) return InvalidArgument(f.path() + ": '" + name + "' has an unexpected shape");
  return std::vector<uint8_t>(t.data, t.data + t.bytes);
}

}  // namespace

StatusOr<AlignBenchmark> LoadAlignBenchmark(const std::string& path) {
  ASSIGN_OR_RETURN(auto file, SafetensorsFile::Open(path));
  const SafetensorsFile& f = *file;
  ASSIGN_OR_RETURN(TensorView edges, f.Get("edges"));
  if (edges.dtype != DType::kI32 || edges.shape.size() != 2 || edges.shape[1] != 2)
    return InvalidArgument(path + ": 'edges' must be I32 [E, 2]");
  const int64_t E = edges.shape[0];
  ASSIGN_OR_RETURN(TensorView pts, f.Get("pred1_pts3d"));
  if (pts.shape.size() != 4 || pts.shape[0] != E || pts.shape[3] != 3)
    return InvalidArgument(path + ": 'pred1_pts3d' must be [E, H, W, 3]");
  const int64_t H = pts.shape[1], W = pts.shape[2];
  ASSIGN_OR_RETURN(TensorView gtp, f.Get("gt_cam2world"));
  if (gtp.shape.size() != 3) return InvalidArgument(path + ": 'gt_cam2world' must be [N, 4, 4]");
  const int N = static_cast<int>(gtp.shape[0]);

  AlignBenchmark b;
  b.problem.num_views = N;
  b.problem.height = static_cast<int>(H);
  b.problem.width = static_cast<int>(W);
  std::vector<int32_t> ij(2 * E);
  std::memcpy(ij.data(), edges.data, sizeof(int32_t) * 2 * E);
  ASSIGN_OR_RETURN(std::vector<float> p1, f.ReadF32("pred1_pts3d", {E, H, W, 3}));
  ASSIGN_OR_RETURN(std::vector<float> p2, f.ReadF32("pred2_pts3d_in_other_view", {E, H, W, 3}));
  ASSIGN_OR_RETURN(std::vector<float> c1, f.ReadF32("pred1_conf", {E, H, W}));
  ASSIGN_OR_RETURN(std::vector<float> c2, f.ReadF32("pred2_conf", {E, H, W}));
  ASSIGN_OR_RETURN(std::vector<uint8_t> o1, ReadU8(f, "pred1_outlier", {E, H, W}));
  ASSIGN_OR_RETURN(std::vector<uint8_t> o2, ReadU8(f, "pred2_outlier", {E, H, W}));
  const size_t P = static_cast<size_t>(H * W);
  for (int64_t e = 0; e < E; ++e) {
    PairPrediction p;
    p.i = ij[2 * e];
    p.j = ij[2 * e + 1];
    p.pts_i.assign(p1.begin() + 3 * P * e, p1.begin() + 3 * P * (e + 1));
    p.pts_j.assign(p2.begin() + 3 * P * e, p2.begin() + 3 * P * (e + 1));
    p.conf_i.assign(c1.begin() + P * e, c1.begin() + P * (e + 1));
    p.conf_j.assign(c2.begin() + P * e, c2.begin() + P * (e + 1));
    b.problem.edges.push_back(std::move(p));
    b.outlier_i.emplace_back(o1.begin() + P * e, o1.begin() + P * (e + 1));
    b.outlier_j.emplace_back(o2.begin() + P * e, o2.begin() + P * (e + 1));
  }
  ASSIGN_OR_RETURN(b.gt_world_from_cam, ReadPoses(f, f.Has("gt_cam2world_f64") ? "gt_cam2world_f64" : "gt_cam2world", N));
  ASSIGN_OR_RETURN(std::vector<float> gf, f.ReadF32("gt_focal", {N}));
  b.gt_focal.assign(gf.begin(), gf.end());
  ASSIGN_OR_RETURN(std::vector<float> gd, f.ReadF32("gt_depth", {N, H, W}));
  for (int v = 0; v < N; ++v) b.gt_depth.emplace_back(gd.begin() + P * v, gd.begin() + P * (v + 1));
  if (f.Has("dust3r_est_cam2world_1thread") && f.Has("dust3r_est_focal_1thread")) {
    ASSIGN_OR_RETURN(b.official_world_from_cam, ReadPoses(f, "dust3r_est_cam2world_1thread", N));
    ASSIGN_OR_RETURN(std::vector<float> of, f.ReadF32("dust3r_est_focal_1thread", {N}));
    b.official_focal.assign(of.begin(), of.end());
  }
  return b;
}

}  // namespace fleetcal::align
