#include "jobs/handlers/pipeline.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <thread>

#include <opencv2/imgproc.hpp>

#include "common/safetensors.h"
#include "common/sha256.h"
#include "jobs/model/inference.h"

namespace fleetcal::jobs {

namespace fs = std::filesystem;

namespace {

// The official loader's geometry (dust3r.utils.image.load_images): the long side
// resized to `size` (each side rounded), then a centred crop to whole patches.
struct ResizeCrop {
  int resized_w = 0, resized_h = 0;
  int x0 = 0, y0 = 0, w = 0, h = 0;
  double scale = 1;  // resized / original
};

ResizeCrop ComputeResizeCrop(int width, int height, int size, int patch) {
  ResizeCrop rc;
  double s = double(size) / std::max(width, height);
  rc.resized_w = static_cast<int>(std::lround(width * s));
  rc.resized_h = static_cast<int>(std::lround(height * s));
  rc.scale = double(rc.resized_w) / width;
  int cx = rc.resized_w / 2, cy = rc.resized_h / 2;
  int halfw = ((2 * cx) / patch) * (patch / 2), halfh = ((2 * cy) / patch) * (patch / 2);
  rc.x0 = cx - halfw;
  rc.y0 = cy - halfh;
  rc.w = 2 * halfw;
  rc.h = 2 * halfh;
  return rc;
}

}  // namespace

StatusOr<ViewSet> LoadViews(const data::Segment& segment, const std::vector<int>& positions,
                            int image_size, int patch_size) {
  if (positions.size() < 2)
    return InvalidArgument("segment " + segment.id + ": need at least 2 frames, got " +
                           std::to_string(positions.size()));
  ViewSet v;
  v.scene = segment.id;
  v.positions = positions;
  model::PreprocessOptions pre;
  pre.size = image_size;
  pre.patch_size = patch_size;
  pre.square_ok = true;  // synthetic and driving frames are never square; keep the geometry simple
  RETURN_IF_ERROR(pre.Check());
  for (int p : positions) {
    if (p < 0 || p >= static_cast<int>(segment.frames.size()))
      return OutOfRange("segment " + segment.id + ": frame position " + std::to_string(p) + " out of range");
    ASSIGN_OR_RETURN(cv::Mat rgb, data::LoadFrameRgb(segment, p));
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    auto img = model::PreprocessImage(bgr, pre);
    if (!img.ok()) return img.status().WithContext(segment.frames[p].image_path);
    torch::Tensor t = *img;  // [3, H, W]
    int h = static_cast<int>(t.size(1)), w = static_cast<int>(t.size(2));
    if (v.images.empty()) {
      v.height = h;
      v.width = w;
    } else if (h != v.height || w != v.width) {
      return InvalidArgument("segment " + segment.id + ": frame " + segment.frames[p].image_path +
                             " pre-processes to " + std::to_string(w) + "x" + std::to_string(h) + ", others to " +
                             std::to_string(v.width) + "x" + std::to_string(v.height));
    }
    // Colours of the pre-processed frame, [H, W, 3] uint8 RGB.
    torch::Tensor u8 = ((t.permute({1, 2, 0}) + 1.0) * 127.5).round().clamp(0, 255).to(torch::kUInt8).contiguous();
    cv::Mat colours(h, w, CV_8UC3);
    std::memcpy(colours.data, u8.data_ptr<uint8_t>(), static_cast<size_t>(h) * w * 3);
    v.images.push_back(t);
    v.rgb.push_back(colours);
    v.timestamps.push_back(segment.frames[p].timestamp);

    ResizeCrop rc = ComputeResizeCrop(rgb.cols, rgb.rows, image_size, patch_size);
    if (rc.w != w || rc.h != h)
      return Internal("pre-processing geometry disagrees with the loader for " + segment.frames[p].image_path);
    if (segment.intrinsics) v.gt_focal.push_back(segment.intrinsics->fx * rc.scale);
    if (segment.has_poses()) v.gt_world_from_cam.push_back(segment.world_from_cam[p]);
    if (!segment.frames[p].depth_path.empty()) {
      ASSIGN_OR_RETURN(cv::Mat depth, data::LoadFrameDepth(segment, p));
      cv::Mat resized;
      cv::resize(depth, resized, cv::Size(rc.resized_w, rc.resized_h), 0, 0, cv::INTER_NEAREST);
      v.gt_depth.push_back(resized(cv::Rect(rc.x0, rc.y0, rc.w, rc.h)).clone());
    }
  }
  if (v.gt_depth.size() != positions.size()) v.gt_depth.clear();
  return v;
}

void PointsInCam(const cv::Mat& depth_j, double focal_j, const Eigen::Matrix4d& cam_i_from_cam_j,
                 std::vector<float>* pts, std::vector<uint8_t>* valid) {
  const int h = depth_j.rows, w = depth_j.cols;
  pts->assign(static_cast<size_t>(h) * w * 3, 0.f);
  valid->assign(static_cast<size_t>(h) * w, 0);
  const Eigen::Matrix3d r = cam_i_from_cam_j.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = cam_i_from_cam_j.topRightCorner<3, 1>();
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      float d = depth_j.at<float>(y, x);
      if (!(d > 0)) continue;
      Eigen::Vector3d q = r * align::BackProject(x, y, d, focal_j, w, h) + t;
      size_t k = static_cast<size_t>(y) * w + x;
      (*pts)[3 * k] = static_cast<float>(q.x());
      (*pts)[3 * k + 1] = static_cast<float>(q.y());
      (*pts)[3 * k + 2] = static_cast<float>(q.z());
      (*valid)[k] = 1;
    }
}

void GtPointsInCam(const ViewSet& v, int i, int j, std::vector<float>* pts, std::vector<uint8_t>* valid) {
  PointsInCam(v.gt_depth[j], v.gt_focal[j], v.gt_world_from_cam[i].inverse() * v.gt_world_from_cam[j], pts, valid);
}

data::Split SplitOfConfig(size_t num_frames, const RunConfig& cfg) {
  data::SplitOptions so;
  so.calibration_frames = cfg.calib_split;
  so.reference_frames = std::max(so.reference_frames, 2 * cfg.calib_split);
  return data::SplitFrames(num_frames, so);
}

int ModelImageSize(const RunConfig& cfg, const model::Dust3rConfig& model) {
  return cfg.image_size > 0 ? cfg.image_size : std::max(model.img_size_w, model.img_size_h);
}

std::vector<int> TestPositions(size_t num_frames, const RunConfig& cfg) {
  const data::Split split = SplitOfConfig(num_frames, cfg);
  std::vector<int> positions;
  for (size_t k = 0; k < split.test.size(); k += cfg.eval.every) {
    positions.push_back(split.test[k]);
    if (cfg.eval.max_frames > 0 && static_cast<int>(positions.size()) >= cfg.eval.max_frames) break;
  }
  return positions;
}

StatusOr<std::vector<std::pair<int, int>>> PairGraph(int n, const std::string& graph) {
  if (n < 2) return InvalidArgument("a pair graph needs at least 2 views, got " + std::to_string(n));
  std::vector<std::pair<int, int>> edges;
  if (graph == "complete") return model::SymmetricPairs(n);
  const bool swin = graph.rfind("swin-", 0) == 0, seq = graph.rfind("seq-", 0) == 0;
  if (swin || seq) {
    int k = std::atoi(graph.c_str() + (swin ? 5 : 4));
    if (k < 1) return InvalidArgument("pair graph '" + graph + "': K must be >= 1");
    for (int i = 0; i < n; ++i)
      for (int d = 1; d <= k && i + d < n; ++d) {
        edges.emplace_back(i, i + d);
        if (swin) edges.emplace_back(i + d, i);
      }
    return edges;
  }
  return InvalidArgument("unknown pair graph '" + graph + "' (complete, swin-K or seq-K)");
}

StatusOr<align::AlignProblem> PredictPairs(model::Dust3rImpl& net, const ViewSet& views,
                                           const std::vector<std::pair<int, int>>& edges,
                                           const std::string& device, JobContext* context,
                                           const std::string& stage) {
  align::AlignProblem problem;
  problem.num_views = static_cast<int>(views.images.size());
  problem.height = views.height;
  problem.width = views.width;
  model::InferenceOptions io;
  io.device = device;
  io.batch_size = 8;
  std::vector<torch::Tensor> images;
  ASSIGN_OR_RETURN(torch::Device dev, model::ParseDevice(device));
  for (const auto& im : views.images) images.push_back(im.to(dev));
  // Chunks of edges so progress moves and a cancel is noticed between them.
  const size_t chunk = 8;
  const size_t hw = static_cast<size_t>(views.height) * views.width;
  auto copy = [](const torch::Tensor& t, size_t n) {
    torch::Tensor c = t.to(torch::kCPU, torch::kFloat).contiguous();
    if (static_cast<size_t>(c.numel()) != n) return std::vector<float>();
    return std::vector<float>(c.data_ptr<float>(), c.data_ptr<float>() + n);
  };
  for (size_t first = 0; first < edges.size(); first += chunk) {
    if (context && context->cancelled()) return Cancelled("cancelled while predicting pairs");
    std::vector<std::pair<int, int>> part(edges.begin() + first,
                                          edges.begin() + std::min(edges.size(), first + chunk));
    ASSIGN_OR_RETURN(auto preds, model::InferPairs(net, images, part, io));
    for (auto& p : preds) {
      align::PairPrediction e;
      e.i = p.i;
      e.j = p.j;
      e.pts_i = copy(p.pts3d_i, hw * 3);
      e.pts_j = copy(p.pts3d_j, hw * 3);
      e.conf_i = copy(p.conf_i, hw);
      e.conf_j = copy(p.conf_j, hw);
      if (e.pts_i.empty() || e.pts_j.empty() || e.conf_i.empty() || e.conf_j.empty())
        return Internal("prediction of pair (" + std::to_string(p.i) + ", " + std::to_string(p.j) +
                        ") has an unexpected shape");
      problem.edges.push_back(std::move(e));
    }
    if (context) context->Progress(stage, double(problem.edges.size()) / edges.size());
  }
  return problem;
}

align::AlignOptions MakeAlignOptions(const RunConfig& c) {
  align::AlignOptions o;
  o.conf_transform = c.align.conf_transform == "none" ? align::ConfTransform::kNone : align::ConfTransform::kLog;
  o.robust = c.align.robust;
  o.mu = c.align.mu;
  o.exclusion_threshold = c.align.exclude_below;
  o.max_iterations = c.align.iterations;
  o.reweight_period = c.align.reweight_every;
  o.pseudo_labels.cutoff = c.pseudo.cutoff;
  o.pseudo_labels.score = c.pseudo.select == "raw" ? align::PseudoLabelScore::kRaw : align::PseudoLabelScore::kCalibrated;
  o.pseudo_labels.keep_fraction = c.pseudo.keep_fraction;
  o.pseudo_labels.keep_by = c.pseudo.keep_by == "view" ? align::KeepBy::kView : align::KeepBy::kScene;
  // The job's own device and threads: the libtorch solver on a CUDA device,
  // the Eigen one (results independent of the thread count) on the CPU.
  o.device = ResolveDevice(c.device);
  o.threads = ResolveThreads(c.threads);
  return o;
}

StatusOr<align::AlignOptions> AlignOptionsForViews(const RunConfig& config, const ViewSet& views,
                                                   const SegmentRef& segment) {
  align::AlignOptions o = MakeAlignOptions(config);
  if (config.align.focal != "known") return o;
  if (views.gt_focal.size() != views.images.size())
    return InvalidArgument("scene " + segment.scene + ": align.focal is \"known\" but segment " + segment.path +
                           " has no intrinsics (meta.json \"intrinsics\"); use align.focal \"fit\"");
  o.known_focals = views.gt_focal;
  return o;
}

std::string ResolveDevice(const std::string& device) {
  if (device == "auto" || device.empty()) return torch::cuda::is_available() ? "cuda:0" : "cpu";
  return device;
}

int ResolveThreads(int threads) {
  return threads > 0 ? threads : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

void SetTorchThreads(int threads) { torch::set_num_threads(ResolveThreads(threads)); }

namespace {
// The shipped tiny model: jobs/model/weights/*.safetensors, looked up from the
// working folder and from the executable's folder (build/ sits in the repo).
StatusOr<std::string> FindShippedModel() {
  std::vector<fs::path> roots = {fs::current_path()};
  char exe[4096];
  ssize_t n = readlink("/proc/self/exe", exe, sizeof(exe) - 1);
  if (n > 0) {
    exe[n] = 0;
    fs::path p = fs::path(exe).parent_path();
    for (int up = 0; up < 3 && !p.empty(); ++up, p = p.parent_path()) roots.push_back(p);
  }
  for (const auto& r : roots) {
    fs::path dir = r / "jobs/model/weights";
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) continue;
    if (fs::exists(dir / "tiny.safetensors")) return (dir / "tiny.safetensors").string();
    for (const auto& e : fs::directory_iterator(dir, ec))
      if (e.path().extension() == ".safetensors") return e.path().string();
  }
  return NotFound("no base model given (run config 'model') and no shipped model in jobs/model/weights/");
}
}  // namespace

StatusOr<BaseModel> LoadBaseModel(const RunConfig& config, const std::string& device) {
  BaseModel b;
  if (config.model.empty()) {
    ASSIGN_OR_RETURN(b.weights_path, FindShippedModel());
  } else {
    b.weights_path = config.model;
  }
  ASSIGN_OR_RETURN(b.sha256, Sha256File(b.weights_path));
  auto net = model::LoadModel(b.weights_path, config.model_config, device);
  if (!net.ok()) return net.status().WithContext("base model " + b.weights_path);
  b.net = *net;
  ASSIGN_OR_RETURN(auto file, SafetensorsFile::Open(b.weights_path));
  if (auto it = file->metadata().find("fleetcal_conf_alpha"); it != file->metadata().end()) {
    char* end = nullptr;
    const double alpha = std::strtod(it->second.c_str(), &end);
    if (end == it->second.c_str() || *end != '\0' || !(alpha > 0))
      return InvalidArgument("base model " + b.weights_path + ": metadata fleetcal_conf_alpha '" + it->second +
                             "' is not a positive number");
    b.conf_alpha = alpha;
  }
  return b;
}

StatusOr<RunConfig> ConfigOfSpec(const JobSpec& spec) {
  nlohmann::json c = spec.spec.contains("config") ? spec.spec["config"] : nlohmann::json::object();
  if (c.is_null()) c = nlohmann::json::object();
  return RunConfig::FromJson(c);
}

StatusOr<std::vector<SegmentRef>> SegmentsOfSpec(const JobSpec& spec) {
  if (!spec.spec.contains("segments") || !spec.spec["segments"].is_array() || spec.spec["segments"].empty())
    return InvalidArgument("job " + spec.job + ": spec has no 'segments' list");
  std::vector<SegmentRef> out;
  for (const auto& s : spec.spec["segments"]) {
    if (!s.is_object() || !s.contains("path") || !s["path"].is_string())
      return InvalidArgument("job " + spec.job + ": a segment entry lacks 'path'");
    SegmentRef r;
    r.path = s["path"].get<std::string>();
    r.scene = s.contains("scene") && s["scene"].is_string() ? s["scene"].get<std::string>()
                                                             : fs::path(r.path).filename().string();
    out.push_back(r);
  }
  return out;
}

}  // namespace fleetcal::jobs
