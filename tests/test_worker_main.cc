// A worker process for the integration tests: the real fleetcal_worker with a
// test-only "sleep" kind, so that the product binary carries no fake kinds.
// The sleep handler sleeps --sleep-ms (in steps, honouring cancel),
// logs, reports progress, and returns one adapter blob naming the job and
// attempt (spec.config.blob_bytes pads it, to exercise chunked uploads) and a
// metric. With spec.config.trajectory_frames = N it reports like the real
// handlers, for the web page's tests: a job of an evaluate node (its spec
// names the calibrate job) stores ground-truth, pretrained and calibrated TUM
// trajectories of N frames plus pretrained/calibrated metrics, any other job
// calibration diagnostics. With spec.config.cloud_points = M as well, the
// evaluation also stores calibrated.ply: M points of a street (grey road,
// red left wall, green right wall) in the calibrated trajectory's frame.
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <csignal>
#include <thread>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "common/curve.h"
#include "common/job.h"
#include "common/logging.h"
#include "tools/child_process.h"
#include "worker/worker.h"

namespace {

// The frame of an estimate: the truth turned about y, scaled and moved (what
// the similarity alignment undoes).
struct Frame {
  double x, y, z;
};
Frame InEstimateFrame(double scale, double x, double y, double z) {
  const double c = std::cos(0.3), s = std::sin(0.3);
  return {scale * (c * x + s * z) + 3.0, scale * y - 1.0, scale * (-s * x + c * z) + 0.5};
}

// A curving drive along +z; the estimates are the truth in another frame and
// scale plus a wobble of `noise` metres (what the alignment cannot undo).
std::string TumTrajectory(int frames, double scale, double noise) {
  std::string out = "# timestamp tx ty tz qx qy qz qw\n";
  for (int k = 0; k < frames; ++k) {
    const double x = 2.0 * std::sin(0.25 * k) + noise * std::sin(1.7 * k);
    const double y = 0.1 * k * noise;
    const double z = 1.5 * k + noise * std::cos(2.3 * k);
    const Frame f = InEstimateFrame(scale, x, y, z);
    char line[256];
    std::snprintf(line, sizeof(line), "%.3f %.9g %.9g %.9g 0 0 0 1\n", 0.1 * k, f.x, f.y, f.z);
    out += line;
  }
  return out;
}

// A street along the drive, as the evaluate handler's binary PLY (float x y
// z, uchar red green blue): road below the cameras (y down), walls 5 m to
// either side.
std::string StreetPly(int frames, int points, double scale) {
  std::string out = "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(points) +
                    "\nproperty float x\nproperty float y\nproperty float z\n"
                    "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  const double length = 1.5 * frames;
  for (int i = 0; i < points; ++i) {
    const double u = std::fmod(i * 0.618034, 1.0), v = std::fmod(i * 0.414214, 1.0), z = length * u;
    const double bend = 2.0 * std::sin(0.25 * z / 1.5);
    double x = 0, y = 0;
    unsigned char rgb[3];
    switch (i % 3) {
      case 0: x = bend - 5 + 10 * v, y = 1.5, rgb[0] = rgb[1] = rgb[2] = 128; break;
      case 1: x = bend - 5, y = 1.5 - 4 * v, rgb[0] = 220, rgb[1] = 40, rgb[2] = 40; break;
      default: x = bend + 5, y = 1.5 - 4 * v, rgb[0] = 40, rgb[1] = 200, rgb[2] = 60; break;
    }
    const Frame f = InEstimateFrame(scale, x, y, z);
    const float xyz[3] = {static_cast<float>(f.x), static_cast<float>(f.y), static_cast<float>(f.z)};
    out.append(reinterpret_cast<const char*>(xyz), sizeof(xyz));
    out.append(reinterpret_cast<const char*>(rgb), 3);
  }
  return out;
}

// config.regress_scene names a scene whose calibrated ATE is planted 4x
// worse (the compare page's tests).
void AddEvaluation(const fleetcal::JobSpec& spec, const nlohmann::json& config, fleetcal::JobResult* r) {
  const std::string scene = spec.scenes.empty() ? "" : spec.scenes[0];
  const int frames = config.value("trajectory_frames", 0), cloud_points = config.value("cloud_points", 0);
  const std::pair<const char*, std::string> trajectories[] = {
      {"gt", TumTrajectory(frames, 1.0, 0.0)},
      {"pretrained", TumTrajectory(frames, 0.2, 0.8)},
      {"calibrated", TumTrajectory(frames, 0.5, 0.15)}};
  for (const auto& [name, text] : trajectories) {
    r->artifacts.push_back({"trajectory", std::string("trajectory_") + name + ".txt", text, "", {scene}});
  }
  if (cloud_points > 0) {
    r->artifacts.push_back({"ply", "calibrated.ply", StreetPly(frames, cloud_points, 0.5), "", {scene}});
  }
  r->metrics.push_back({scene, "pretrained", "ate_m", 0.8});
  r->metrics.push_back({scene, "calibrated", "ate_m", scene == config.value("regress_scene", "") ? 0.6 : 0.15});
  r->metrics.push_back({scene, "pretrained", "afe_pct", 12.0});
  r->metrics.push_back({scene, "calibrated", "afe_pct", 3.0});
}

void AddCalibration(const fleetcal::JobSpec& spec, fleetcal::JobResult* r) {
  for (const auto& scene : spec.scenes) {
    r->metrics.push_back({scene, "calibration", "pseudo_coverage_view1", 0.61});
    r->metrics.push_back({scene, "calibration", "pseudo_coverage_view2", 0.58});
    r->metrics.push_back({scene, "calibration", "seconds_train", 2.5});
  }
}

std::atomic<bool> g_stop{false};
int64_t g_sleep_ms = 50;    // --sleep-ms; spec.config.sleep_ms wins when present
int64_t g_blob_bytes = 0;   // --blob-bytes; spec.config.blob_bytes wins when present
void OnSignal(int) { g_stop = true; }

fleetcal::StatusOr<fleetcal::JobResult> Sleep(const fleetcal::JobSpec& spec,
                                              fleetcal::JobContext& ctx) {
  const nlohmann::json config = spec.spec.value("config", nlohmann::json::object());
  const int64_t ms = config.value("sleep_ms", g_sleep_ms);
  const int64_t pad = config.value("blob_bytes", g_blob_bytes);
  ctx.Log("sleeping " + std::to_string(ms) + " ms, attempt " + std::to_string(spec.attempt));
  // spec.config.fail_attempts: the first N attempts fail (retryable), for
  // tests of retries and of the logs of failed attempts.
  if (spec.attempt <= config.value("fail_attempts", 0)) {
    ctx.Log("attempt " + std::to_string(spec.attempt) + " fails on purpose");
    return fleetcal::Unavailable("test: attempt " + std::to_string(spec.attempt) + " failed");
  }
  auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
  while (std::chrono::steady_clock::now() < end) {
    if (ctx.cancelled()) return fleetcal::Cancelled("job " + spec.job + " cancelled");
    ctx.Progress("sleep", 0.5);
    std::this_thread::sleep_for(std::chrono::milliseconds(std::min<int64_t>(ms, 20)));
  }
  fleetcal::JobResult r;
  fleetcal::JobArtifact a;
  a.kind = "adapter";
  a.name = "adapter.bin";
  a.bytes = "job=" + spec.job + " attempt=" + std::to_string(spec.attempt) + "\n";
  for (int64_t i = 0; i < pad; ++i) a.bytes.push_back(static_cast<char>((i * 131 + 7) & 0xff));
  a.scenes = spec.scenes;
  r.artifacts.push_back(std::move(a));
  r.metrics.push_back({spec.scenes.empty() ? "" : spec.scenes[0], "test", "sleep_ms",
                       static_cast<double>(ms)});
  if (const int frames = config.value("trajectory_frames", 0); frames > 0) {
    if (spec.spec.contains("calibrate_job")) {
      AddEvaluation(spec, config, &r);
    } else {
      AddCalibration(spec, &r);
    }
  }
  ctx.Log("done");
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  fleetcal::tools::CatchStopSignals(OnSignal);  // spawned with both blocked
  CLI::App app{"fleetcal test worker (sleep kind)"};
  fleetcal::worker::WorkerOptions o;
  app.add_option("--connect", o.connect);
  app.add_option("--id", o.id);
  app.add_option("--slots", o.slots);
  app.add_option("--heartbeat-ms", o.heartbeat_ms);
  app.add_option("--liveness", o.liveness);
  app.add_option("--result-retry-ms", o.result_retry_ms);
  app.add_option("--reconnect-max-ms", o.reconnect_max_ms);
  app.add_option("--scratch", o.scratch_root);
  app.add_option("--drain-timeout-ms", o.drain_timeout_ms, "on SIGTERM: wait this long for jobs");
  app.add_option("--sleep-ms", g_sleep_ms, "how long a sleep job sleeps");
  app.add_option("--blob-bytes", g_blob_bytes, "pad each job's adapter to about this size (chunked uploads)");
  std::vector<std::string> kinds = {"sleep"};
  app.add_option("--kinds", kinds, "kinds the sleep handler takes (default: sleep)")->delimiter(',');
  fleetcal::curve::KeyFiles keys;
  app.add_option("--keys", keys.dir, "CURVE keys folder (fleetcal keygen), as the real worker's --keys");
  CLI11_PARSE(app, argc, argv);
  (void)fleetcal::InitLogging("info", false, "test-worker");
  auto loaded = fleetcal::curve::LoadClientKeys(keys, "worker");
  if (!loaded.ok()) {
    spdlog::error("{}", loaded.status().ToString());
    return 2;
  }
  o.curve_keys = std::move(*loaded);
  fleetcal::HandlerRegistry registry;
  for (const auto& kind : kinds) registry.Register(kind, Sleep);
  fleetcal::worker::Worker w(o, &registry);
  auto st = w.Run(g_stop);
  if (!st.ok()) {
    spdlog::error("{}", st.ToString());
    return 1;
  }
  return 0;
}
