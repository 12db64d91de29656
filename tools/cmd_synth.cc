// fleetcal synth: synthetic driving segments with exact ground truth.
#include <chrono>
#include <iostream>
#include <memory>
#include <sstream>

#include <spdlog/spdlog.h>

#include "jobs/data/synth.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct SynthCliOptions {
  std::string out;
  int segments = 1;
  int frames = 200;
  double fps = 10;
  std::string size = "512x384";
  std::string domain = "day";
  std::string scenery = "street";
  uint64_t seed = 0;
  int moving_cars = -1;
  int threads = 1;
  bool force = false;
};

int RunSynth(const SynthCliOptions& o) {
  data::SynthOptions opt;
  int w = 0, h = 0;
  char x = 0;
  std::istringstream size(o.size);
  if (!(size >> w >> x >> h) || x != 'x' || !size.eof()) {
    std::cerr << "synth: --size must look like 512x384, got '" << o.size << "'\n";
    return kExitUsage;
  }
  auto domain = data::ParseSynthDomain(o.domain);
  if (!domain.ok()) {
    std::cerr << "synth: " << domain.status().message() << "\n";
    return kExitUsage;
  }
  auto scenery = data::ParseSynthScenery(o.scenery);
  if (!scenery.ok()) {
    std::cerr << "synth: " << scenery.status().message() << "\n";
    return kExitUsage;
  }
  opt.scenery = *scenery;
  opt.width = w;
  opt.height = h;
  opt.frames = o.frames;
  opt.fps = o.fps;
  opt.domain = *domain;
  opt.seed = o.seed;
  opt.moving_cars = o.moving_cars;
  opt.threads = o.threads;
  opt.overwrite = o.force;
  if (auto st = opt.Validate(); !st.ok()) {
    std::cerr << st.message() << "\n";  // names the command and the option
    return kExitUsage;
  }
  auto t0 = std::chrono::steady_clock::now();
  auto entries = data::WriteSynthSet(o.out, o.segments, opt);
  if (!entries.ok()) {
    spdlog::error("synth: {}", entries.status().ToString());
    return entries.status().code() == StatusCode::kInvalidArgument ||
                   entries.status().code() == StatusCode::kAlreadyExists
               ? kExitUsage
               : kExitFailed;
  }
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  for (const auto& e : *entries) std::cout << e.id << "\t" << e.path << "\n";
  spdlog::info("synth: {} segments of {} frames at {}x{} ({}) in {:.1f} s; list: {}/segments.txt",
               entries->size(), o.frames, w, h, o.domain, secs, o.out);
  return kExitOk;
}

Command kSynth("synth", "Render synthetic driving segments with ground-truth depth and poses",
               [](CLI::App* app) -> RunFn {
                 auto o = std::make_shared<SynthCliOptions>();
                 app->add_option("--out", o->out, "output folder (segments + segments.txt)")->required();
                 app->add_option("--segments", o->segments, "number of segments")->capture_default_str();
                 app->add_option("--frames", o->frames, "frames per segment")->capture_default_str();
                 app->add_option("--fps", o->fps,
                                 "frames per second (the same drive at a lower rate: more motion between frames)")
                     ->capture_default_str();
                 app->add_option("--size", o->size, "image size WxH")->capture_default_str();
                 app->add_option("--domain", o->domain, "day, dusk, night, fog or truck")->capture_default_str();
                 app->add_option("--scenery", o->scenery, "street, or clutter (objects of every size: depth needs both views)")
                     ->capture_default_str();
                 app->add_option("--seed", o->seed, "seed of the set (geometry per segment)")->capture_default_str();
                 app->add_option("--moving-cars", o->moving_cars, "moving cars per segment (-1: 0-2 from the seed)")
                     ->capture_default_str();
                 app->add_option("--threads", o->threads, "segments rendered in parallel")->capture_default_str();
                 app->add_flag("--force", o->force, "replace segment folders that exist");
                 return [o] { return RunSynth(*o); };
               });

}  // namespace
}  // namespace fleetcal::tools
