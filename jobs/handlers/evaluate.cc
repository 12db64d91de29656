// The evaluate job (paper Sec. 4.1): every k-th frame of the test split, the
// pretrained and the self-calibrated model each through pairs and global
// alignment; ATE, AFE, relative rotation error and, with ground-truth depth,
// the pairwise point error (Eq. 11-12). Trajectories (TUM), a PLY and the
// calibrated cameras (focal, pose, image per frame) are the artifacts. The
// pretrained result is cached on the worker per (segment content, base model
// hash, config hash), so a rerun does not redo it.
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include <spdlog/spdlog.h>

#include "common/fs.h"
#include "common/sha256.h"
#include "jobs/eval/export.h"
#include "jobs/eval/metrics.h"
#include "jobs/eval/reconstruction.h"
#include "jobs/handlers/handlers.h"
#include "jobs/handlers/pipeline.h"
#include "jobs/model/lora.h"

namespace fleetcal::jobs {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct VariantResult {
  std::map<std::string, double> metrics;
  std::vector<eval::TimedPose> trajectory;  // estimated camera-to-world, as aligned
  std::vector<eval::ColoredPoint> cloud;
  std::vector<double> focals;  // as aligned (fitted or known), pixels at the views' size
};

StatusOr<VariantResult> EvaluateModel(model::Dust3rImpl& net, const ViewSet& views,
                                      const std::vector<std::pair<int, int>>& edges,
                                      const align::AlignOptions& align_options, const std::string& device,
                                      JobContext& ctx, const std::string& variant) {
  ASSIGN_OR_RETURN(align::AlignProblem problem, PredictPairs(net, views, edges, device, &ctx, "predict " + variant));
  ctx.Progress("align " + variant, 0);
  auto aligned = align::GlobalAlign(problem, align_options);
  if (!aligned.ok()) return aligned.status().WithContext("scene " + views.scene + ": " + variant + " global alignment");
  VariantResult r;
  std::vector<Eigen::Matrix4d> est;
  for (size_t k = 0; k < aligned->views.size(); ++k) {
    est.push_back(aligned->views[k].world_from_cam);
    r.focals.push_back(aligned->views[k].focal);
    r.trajectory.push_back({views.timestamps[k], aligned->views[k].world_from_cam});
  }
  if (views.gt_world_from_cam.size() == views.images.size()) {
    ASSIGN_OR_RETURN(eval::AteResult ate, eval::ComputeAteFromPoses(est, views.gt_world_from_cam));
    r.metrics["ate_m"] = ate.rmse;
    // NaN where the truth does not move: no direction, no step to compare.
    for (const auto& [name, value] : {std::pair<const char*, double>{"ate_along_m", ate.along_rmse},
                                      {"ate_cross_m", ate.cross_rmse},
                                      {"step_err", ate.step_length_err}}) {
      if (std::isfinite(value)) r.metrics[name] = value;
    }
    ASSIGN_OR_RETURN(eval::RotationErrorStats rre, eval::RelativeRotationError(est, views.gt_world_from_cam));
    r.metrics["rre_deg"] = rre.mean_deg;
  }
  // A known focal is the truth by construction: AFE would measure nothing of
  // the method, so it is not reported.
  if (views.gt_focal.size() == views.images.size() && align_options.known_focals.empty()) {
    ASSIGN_OR_RETURN(double afe, eval::MeanRelativeFocalError(r.focals, views.gt_focal));
    r.metrics["afe_pct"] = 100.0 * afe;
  }
  if (!views.gt_depth.empty() && views.gt_world_from_cam.size() == views.images.size() &&
      views.gt_focal.size() == views.images.size()) {
    double sum = 0;
    int n = 0;
    for (const auto& e : problem.edges) {
      std::vector<float> gi, gj;
      std::vector<uint8_t> vi, vj;
      GtPointsInCam(views, e.i, e.i, &gi, &vi);
      GtPointsInCam(views, e.i, e.j, &gj, &vj);
      auto err = eval::PairwisePointError(e.pts_i, e.pts_j, gi, gj, vi, vj);
      if (err.ok() && std::isfinite(*err)) {
        sum += *err;
        ++n;
      }
    }
    if (n > 0) r.metrics["point_err"] = sum / n;
  }
  // The aligned cloud, every other pixel, coloured.
  for (size_t k = 0; k < aligned->views.size(); ++k) {
    const auto& av = aligned->views[k];
    for (int y = 0; y < views.height; y += 2)
      for (int x = 0; x < views.width; x += 2) {
        double d = av.depth[static_cast<size_t>(y) * views.width + x];
        if (!(d > 0) || !std::isfinite(d)) continue;
        Eigen::Vector3d p = align::BackProject(x, y, d, av.focal, views.width, views.height);
        Eigen::Vector3d q = av.world_from_cam.topLeftCorner<3, 3>() * p + av.world_from_cam.topRightCorner<3, 1>();
        const auto& c = views.rgb[k].at<cv::Vec3b>(y, x);
        r.cloud.push_back({q.cast<float>(), {c[0], c[1], c[2]}});
      }
  }
  r.metrics["align_loss"] = aligned->final_loss;
  ctx.Progress("align " + variant, 1);
  return r;
}

// What the pretrained result depends on: the segment's content (meta, poses,
// the frames used), the base model and the run config.
StatusOr<std::string> PretrainedCacheKey(const data::Segment& seg, const ViewSet& views, const BaseModel& base,
                                         const RunConfig& cfg) {
  Sha256 h;
  h.Update(base.sha256);
  h.Update(cfg.Hash());
  for (const char* f : {"meta.json", "poses.txt"}) {
    auto bytes = ReadFile(seg.path + "/" + f);
    if (bytes.ok()) h.Update(*bytes);
  }
  for (int p : views.positions) {
    std::error_code ec;
    const auto& path = seg.frames[p].image_path;
    auto size = fs::file_size(path, ec);
    auto mtime = fs::last_write_time(path, ec).time_since_epoch().count();
    h.Update(path + ":" + std::to_string(size) + ":" + std::to_string(mtime) + ";");
  }
  return h.HexDigest();
}

std::string CacheDir() {
  if (const char* d = std::getenv("FLEETCAL_CACHE_DIR"); d && *d) return d;
  if (const char* home = std::getenv("HOME"); home && *home) return std::string(home) + "/.cache/fleetcal";
  return "/tmp/fleetcal-cache";
}

json ToJson(const VariantResult& r) {
  json traj = json::array();
  for (const auto& p : r.trajectory) {
    json m = json::array();
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) m.push_back(p.world_from_cam(a, b));
    traj.push_back({{"t", p.timestamp}, {"m", m}});
  }
  return {{"metrics", r.metrics}, {"trajectory", traj}};
}

std::optional<VariantResult> FromJson(const json& j) {
  if (!j.is_object() || !j.contains("metrics") || !j.contains("trajectory")) return std::nullopt;
  VariantResult r;
  for (auto it = j["metrics"].begin(); it != j["metrics"].end(); ++it) {
    if (!it.value().is_number()) return std::nullopt;
    r.metrics[it.key()] = it.value().get<double>();
  }
  for (const auto& p : j["trajectory"]) {
    if (!p.contains("m") || p["m"].size() != 16) return std::nullopt;
    eval::TimedPose tp;
    tp.timestamp = p.value("t", 0.0);
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) tp.world_from_cam(a, b) = p["m"][a * 4 + b].get<double>();
    r.trajectory.push_back(tp);
  }
  return r;
}

// The calibrated cameras for `fleetcal export --format colmap`: the PLY has
// the points, this the images, focals and poses they were aligned with.
std::string ReconstructionOf(const std::string& scene, const data::Segment& seg, const ViewSet& views,
                             const VariantResult& r) {
  eval::Reconstruction rec;
  rec.scene = scene;
  rec.width = views.width;
  rec.height = views.height;
  for (size_t k = 0; k < r.trajectory.size(); ++k) {
    eval::ReconstructionView v;
    v.image_name = fs::path(seg.frames[views.positions[k]].image_path).filename().string();
    v.timestamp = r.trajectory[k].timestamp;
    v.focal = r.focals[k];
    v.world_from_cam = r.trajectory[k].world_from_cam;
    rec.views.push_back(v);
  }
  return eval::FormatReconstruction(rec);
}

}  // namespace

StatusOr<JobResult> RunEvaluate(const JobSpec& spec, JobContext& ctx) {
  ASSIGN_OR_RETURN(RunConfig cfg, ConfigOfSpec(spec));
  ASSIGN_OR_RETURN(std::vector<SegmentRef> segments, SegmentsOfSpec(spec));
  if (segments.size() != 1)
    return InvalidArgument("job " + spec.job + ": an evaluate job takes one segment, got " +
                           std::to_string(segments.size()));
  const SegmentRef& ref = segments[0];
  std::string adapter_path;
  if (spec.spec.contains("inputs") && spec.spec["inputs"].contains("adapter") &&
      spec.spec["inputs"]["adapter"].contains("path"))
    adapter_path = spec.spec["inputs"]["adapter"]["path"].get<std::string>();
  if (adapter_path.empty())
    return FailedPrecondition("job " + spec.job + ": no adapter input (from calibrate job " +
                              spec.spec.value("calibrate_job", std::string("?")) + ")");
  const std::string device = ResolveDevice(cfg.device);
  SetTorchThreads(cfg.threads);

  ctx.Progress("load", 0);
  auto seg = data::ReadSegment(ref.path);
  if (!seg.ok()) return seg.status().WithContext("scene " + ref.scene);
  if (!seg->has_poses())
    return InvalidArgument("scene " + ref.scene + ": segment " + ref.path +
                           " has no ground-truth poses (poses.txt); evaluate needs them for ATE");
  const std::vector<int> positions = TestPositions(seg->frames.size(), cfg);
  if (positions.size() < 3)
    return InvalidArgument("scene " + ref.scene + ": the test split gives " + std::to_string(positions.size()) +
                           " frames at every " + std::to_string(cfg.eval.every) + "th; ATE needs at least 3");

  ASSIGN_OR_RETURN(BaseModel base, LoadBaseModel(cfg, device));
  const auto& mc = base.net->config();
  const int size = ModelImageSize(cfg, mc);
  ASSIGN_OR_RETURN(ViewSet views, LoadViews(*seg, positions, size, mc.patch_size));
  ASSIGN_OR_RETURN(auto edges, PairGraph(static_cast<int>(views.images.size()), cfg.pair_graph));
  ASSIGN_OR_RETURN(align::AlignOptions align_options, AlignOptionsForViews(cfg, views, ref));

  // Pretrained: from the cache when this exact evaluation ran before.
  ASSIGN_OR_RETURN(std::string key, PretrainedCacheKey(*seg, views, base, cfg));
  const std::string cache_file = CacheDir() + "/pretrained/" + key + ".json";
  std::optional<VariantResult> pretrained;
  bool cached = false;
  if (auto bytes = ReadFile(cache_file); bytes.ok()) {
    auto j = json::parse(*bytes, nullptr, false);
    pretrained = FromJson(j);
    cached = pretrained.has_value();
  }
  if (!pretrained) {
    ASSIGN_OR_RETURN(VariantResult r,
                     EvaluateModel(*base.net, views, edges, align_options, device, ctx, "pretrained"));
    pretrained = std::move(r);
    if (MakeDirs(CacheDir() + "/pretrained").ok()) {
      Status st = WriteFileAtomic(cache_file, ToJson(*pretrained).dump());
      if (!st.ok()) spdlog::warn("evaluate {}: cannot cache the pretrained result: {}", spec.job, st.ToString());
    }
  }
  ctx.Log(std::string("evaluate: pretrained ") + (cached ? "from cache" : "computed") + ", ATE " +
          std::to_string(pretrained->metrics.count("ate_m") ? pretrained->metrics["ate_m"] : NAN));
  if (ctx.cancelled()) return Cancelled("job " + spec.job + " cancelled");

  // Calibrated: the base model plus the scene's adapter, merged for speed.
  auto loaded = model::LoadAdapter(*base.net, adapter_path, base.sha256);
  if (!loaded.ok()) return loaded.status().WithContext("adapter of job " + spec.spec.value("calibrate_job", std::string("?")));
  model::MergeLora(*base.net);
  ASSIGN_OR_RETURN(VariantResult calibrated,
                   EvaluateModel(*base.net, views, edges, align_options, device, ctx, "calibrated"));

  JobResult result;
  for (const auto& [variant, r] : {std::pair<std::string, const VariantResult*>{"pretrained", &*pretrained},
                                   {"calibrated", &calibrated}}) {
    for (const auto& [name, value] : r->metrics) result.metrics.push_back({ref.scene, variant, name, value});
    JobArtifact t;
    t.kind = "trajectory";
    t.name = "trajectory_" + variant + ".txt";
    t.bytes = eval::FormatTumTrajectory(r->trajectory);
    t.scenes = {ref.scene};
    result.artifacts.push_back(t);
  }
  std::vector<eval::TimedPose> gt;
  for (size_t k = 0; k < views.gt_world_from_cam.size(); ++k) gt.push_back({views.timestamps[k], views.gt_world_from_cam[k]});
  result.artifacts.push_back({"trajectory", "trajectory_gt.txt", eval::FormatTumTrajectory(gt), "", {ref.scene}});
  const std::string ply_path = ctx.scratch_dir() + "/calibrated.ply";
  RETURN_IF_ERROR(eval::WritePly(ply_path, calibrated.cloud));
  result.artifacts.push_back({"ply", "calibrated.ply", "", ply_path, {ref.scene}});
  result.artifacts.push_back(
      {"cameras", "cameras_calibrated.json", ReconstructionOf(ref.scene, *seg, views, calibrated), "", {ref.scene}});
  json diag = {{"job", spec.job},
               {"scene", ref.scene},
               {"frames", positions},
               {"pairs", edges.size()},
               {"pretrained_cached", cached},
               {"base_model_sha256", base.sha256},
               {"adapter_scenes", loaded->scenes},
               {"run_config_sha256", cfg.Hash()},
               {"focal", cfg.align.focal},
               {"pretrained", pretrained->metrics},
               {"calibrated", calibrated.metrics}};
  result.artifacts.push_back({"diagnostics", "evaluate_diagnostics.json", diag.dump(2), "", {ref.scene}});
  ctx.Progress("done", 1);
  return result;
}

}  // namespace fleetcal::jobs
