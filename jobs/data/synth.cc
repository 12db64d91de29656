#include "jobs/data/synth.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "jobs/data/synth_internal.h"

namespace fleetcal::data {
namespace fs = std::filesystem;

StatusOr<SynthDomain> ParseSynthDomain(const std::string& name) {
  if (name == "day") return SynthDomain::kDay;
  if (name == "dusk") return SynthDomain::kDusk;
  if (name == "night") return SynthDomain::kNight;
  if (name == "fog") return SynthDomain::kFog;
  if (name == "truck") return SynthDomain::kTruck;
  return InvalidArgument("unknown domain '" + name + "' (use day, dusk, night, fog or truck)");
}

const char* SynthDomainName(SynthDomain domain) {
  switch (domain) {
    case SynthDomain::kDay: return "day";
    case SynthDomain::kDusk: return "dusk";
    case SynthDomain::kNight: return "night";
    case SynthDomain::kFog: return "fog";
    case SynthDomain::kTruck: return "truck";
  }
  return "day";
}

StatusOr<SynthScenery> ParseSynthScenery(const std::string& name) {
  if (name == "street") return SynthScenery::kStreet;
  if (name == "clutter") return SynthScenery::kClutter;
  return InvalidArgument("unknown scenery '" + name + "' (use street or clutter)");
}

const char* SynthSceneryName(SynthScenery scenery) {
  return scenery == SynthScenery::kClutter ? "clutter" : "street";
}

Status SynthOptions::Validate() const {
  if (frames < 1 || frames > 100000) return InvalidArgument("synth: --frames must be in [1, 100000]");
  if (width < 16 || height < 16 || width > 8192 || height > 8192)
    return InvalidArgument("synth: --size must be between 16x16 and 8192x8192");
  if (fps <= 0) return InvalidArgument("synth: --fps must be positive");
  if (moving_cars > 20) return InvalidArgument("synth: --moving-cars: at most 20");
  if (threads < 1) return InvalidArgument("synth: --threads must be >= 1");
  return Status::Ok();
}

struct SynthScene::Impl {
  synth::Scene scene;
};

SynthScene::SynthScene(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SynthScene::~SynthScene() = default;

std::unique_ptr<SynthScene> SynthScene::Generate(uint64_t scene_seed, const SynthOptions& options) {
  auto impl = std::make_unique<Impl>();
  synth::BuildScene(scene_seed, options, &impl->scene);
  return std::unique_ptr<SynthScene>(new SynthScene(std::move(impl)));
}

const Intrinsics& SynthScene::intrinsics() const { return impl_->scene.intrinsics; }
int SynthScene::num_frames() const { return impl_->scene.options.frames; }
Eigen::Matrix4d SynthScene::WorldFromCam(int frame) const { return impl_->scene.WorldFromCam(frame); }

SynthFrame SynthScene::Render(int frame) const {
  SynthFrame f;
  synth::RenderFrame(impl_->scene, frame, &f.rgb, &f.depth);
  f.world_from_cam = WorldFromCam(frame);
  return f;
}

uint64_t SynthSceneSeed(uint64_t seed, int index) {
  // splitmix64 of (seed, index): neighbouring seeds give unrelated streets.
  uint64_t z = seed * 0x9E3779B97F4A7C15ULL + uint64_t(index) + 0x632BE59BD9B4E019ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

namespace {

Status WritePng(const std::string& path, const cv::Mat& m) {
  try {
    if (!cv::imwrite(path, m, {cv::IMWRITE_PNG_COMPRESSION, 1})) return IoError(path + ": cannot write PNG");
  } catch (const cv::Exception& e) {
    return IoError(path + ": cannot write PNG: " + e.what());
  }
  return Status::Ok();
}

Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.flush();
  if (!out) return IoError(path + ": cannot write");
  return Status::Ok();
}

std::string FrameName(int i, const char* ext) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%06d.%s", i, ext);
  return buf;
}

}  // namespace

Status WriteSynthSegment(const std::string& dir, const std::string& id, uint64_t scene_seed,
                         const SynthOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  std::error_code ec;
  const fs::path target = fs::path(dir).lexically_normal();
  if (fs::exists(target, ec) && !options.overwrite) {
    return AlreadyExists(target.string() + ": exists (remove it, pick another --out, or --force)");
  }
  fs::create_directories(target.parent_path(), ec);
  const fs::path tmp = target.string() + ".tmp-" + std::to_string(scene_seed % 1000000007ULL);
  fs::remove_all(tmp, ec);
  if (!fs::create_directories(tmp / "images", ec) || !fs::create_directories(tmp / "depth", ec)) {
    return IoError(tmp.string() + ": cannot create: " + ec.message());
  }
  auto fail = [&](const Status& st) {
    std::error_code ignored;
    fs::remove_all(tmp, ignored);
    return st;
  };
  auto scene = SynthScene::Generate(scene_seed, options);
  std::string poses;
  for (int i = 0; i < options.frames; ++i) {
    SynthFrame f = scene->Render(i);
    cv::Mat bgr;
    cv::cvtColor(f.rgb, bgr, cv::COLOR_RGB2BGR);
    // 16-bit millimetres; 0 = no depth (sky, or beyond 65.535 m).
    cv::Mat mm(f.depth.size(), CV_16U);
    for (int v = 0; v < mm.rows; ++v) {
      const float* d = f.depth.ptr<float>(v);
      uint16_t* o = mm.ptr<uint16_t>(v);
      for (int u = 0; u < mm.cols; ++u) {
        double x = std::round(double(d[u]) * 1000.0);
        o[u] = (d[u] > 0 && x <= 65535.0) ? uint16_t(x) : 0;
      }
    }
    Status st = WritePng((tmp / "images" / FrameName(i, "png")).string(), bgr);
    if (st.ok()) st = WritePng((tmp / "depth" / FrameName(i, "png")).string(), mm);
    if (!st.ok()) return fail(st);
    poses += FormatPoseLine(i, f.world_from_cam);
  }
  const Intrinsics& k = scene->intrinsics();
  nlohmann::json meta = {
      {"id", id},
      {"camera", "FRONT"},
      {"width", options.width},
      {"height", options.height},
      {"fps", options.fps},
      {"intrinsics", {{"fx", k.fx}, {"fy", k.fy}, {"cx", k.cx}, {"cy", k.cy}}},
      {"source", {{"generator", "fleetcal synth"}, {"domain", SynthDomainName(options.domain)},
                  {"scenery", SynthSceneryName(options.scenery)},
                  {"scene_seed", std::to_string(scene_seed)}}},
  };
  Status st = WriteText((tmp / "meta.json").string(), meta.dump(2) + "\n");
  if (st.ok()) st = WriteText((tmp / "poses.txt").string(), poses);
  if (!st.ok()) return fail(st);
  if (fs::exists(target, ec)) fs::remove_all(target, ec);
  fs::rename(tmp, target, ec);
  if (ec) return fail(IoError(target.string() + ": cannot move the finished segment in place: " + ec.message()));
  return Status::Ok();
}

StatusOr<std::vector<SynthSegmentEntry>> WriteSynthSet(const std::string& out_dir, int count,
                                                       const SynthOptions& options) {
  RETURN_IF_ERROR(options.Validate());
  if (count < 1) return InvalidArgument("synth: --segments must be >= 1");
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (!fs::is_directory(out_dir, ec)) return IoError(out_dir + ": cannot create folder");
  const fs::path root = fs::absolute(out_dir, ec).lexically_normal();
  std::vector<SynthSegmentEntry> entries(static_cast<size_t>(count));
  for (int i = 0; i < count; ++i) {
    // Street segments keep the plain "<domain>-<seed>-<NNN>"; clutter ones say so.
    const char* prefix = options.scenery == SynthScenery::kClutter ? "clutter-" : "";
    char name[112];
    std::snprintf(name, sizeof(name), "%s%s-%llu-%03d", prefix, SynthDomainName(options.domain),
                  static_cast<unsigned long long>(options.seed), i);
    entries[size_t(i)] = {name, (root / name).string()};
  }
  std::atomic<int> next{0};
  std::mutex mu;
  Status first_error;
  auto work = [&] {
    for (int i; (i = next.fetch_add(1)) < count;) {
      Status st = WriteSynthSegment(entries[size_t(i)].path, entries[size_t(i)].id,
                                    SynthSceneSeed(options.seed, i), options);
      if (!st.ok()) {
        std::lock_guard<std::mutex> lock(mu);
        if (first_error.ok()) first_error = st;
        next = count;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::min(options.threads, count); ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  if (!first_error.ok()) return first_error;
  std::string list = "# fleetcal synth --domain " + std::string(SynthDomainName(options.domain)) +
                     " --scenery " + SynthSceneryName(options.scenery) + " --seed " + std::to_string(options.seed) + "\n";
  for (const auto& e : entries) list += e.id + "\t" + e.path + "\n";
  RETURN_IF_ERROR(WriteText((root / "segments.txt").string(), list));
  return entries;
}

}  // namespace fleetcal::data
