// fleetcal bench model: forward time per image pair and LoRA training-step time
// with 1 and 2 CPU threads, of `--config small` (the default): the reference
// config A (built in code, random weights: timing does not depend on the
// values) and the shipped tiny model (jobs/model/weights/, skipped when
// absent); or of `--config released`: the released DUSt3R configuration
// (ViT-L/16 encoder, ViT-B decoder, DPT head) at 512x384, seeded random weights.
// Times are the median of --iters runs after --warmup runs; speeds are also
// quoted as ratios against the first thread count of the same model in this
// process (the machine may be shared). Peak RSS is the process's high-water
// mark after each stage (getrusage), so a later row never shows less.
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <memory>

#include <sys/resource.h>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "jobs/model/dust3r.h"
#include "jobs/model/lora.h"
#include "jobs/train/finetune.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct BenchModelOptions {
  std::string tiny;  // weights of the shipped tiny model; empty: look in jobs/model/weights/
  std::string device = "cpu";
  std::vector<int> threads = {1, 2};
  int iters = 10;
  int warmup = 2;
  std::string config = "small";  // "small" (config A, tiny) or "released"
  bool json = false;
};

struct Subject {
  std::string name;
  model::Dust3rConfig config;
  std::string weights;  // empty: random init
  int64_t h = 0, w = 0;
};

struct Row {
  std::string model;
  int threads = 0;
  int64_t h = 0, w = 0;
  double forward_ms_per_pair = 0;
  double lora_step_ms = 0;  // one step of batch 2
  double forward_speedup = 1, step_speedup = 1;  // vs the 1-thread row of the model
  double peak_rss_mib_forward = 0, peak_rss_mib_step = 0;  // the process's, after each stage
};

double PeakRssMib() {
  struct rusage u {};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;  // ru_maxrss is in KiB on Linux
}

template <typename Fn>
double MedianMs(int iters, int warmup, Fn&& fn) {
  for (int i = 0; i < warmup; ++i) fn();  // allocator, lazy init
  std::vector<double> ms;
  for (int i = 0; i < iters; ++i) {
    auto t0 = std::chrono::steady_clock::now();
    fn();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                     .count());
  }
  std::sort(ms.begin(), ms.end());
  return ms[ms.size() / 2];
}

model::Dust3rConfig ConfigA() {
  model::Dust3rConfig c;  // A_config.json of the reference data
  c.img_size_h = c.img_size_w = 64;
  c.enc_embed_dim = 96;
  c.enc_depth = 2;
  c.enc_num_heads = 4;
  c.dec_embed_dim = 64;
  c.dec_depth = 2;
  c.dec_num_heads = 4;
  c.head_type = model::HeadType::kLinear;
  return c;
}

std::string FindTiny(const std::string& given) {
  if (!given.empty()) return given;
  namespace fs = std::filesystem;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator("jobs/model/weights", ec)) {
    if (e.path().extension() == ".safetensors") return e.path().string();
  }
  return "";
}

StatusOr<Row> Measure(const Subject& s, int threads, const BenchModelOptions& o) {
  torch::set_num_threads(threads);
  ASSIGN_OR_RETURN(torch::Device device, model::ParseDevice(o.device));
  std::shared_ptr<model::Dust3rImpl> net;
  if (s.weights.empty()) {
    torch::manual_seed(0);
    net = std::make_shared<model::Dust3rImpl>(s.config);
    net->to(device);
  } else {
    ASSIGN_OR_RETURN(net, model::LoadModel(s.weights, "", o.device));
  }
  torch::manual_seed(1);
  // Both directions of one pair in one batch, as the calibration runs them.
  auto a = torch::rand({1, 3, s.h, s.w}, device) * 2 - 1;
  auto b = torch::rand({1, 3, s.h, s.w}, device) * 2 - 1;
  auto img1 = torch::cat({a, b}), img2 = torch::cat({b, a});
  Row row;
  row.model = s.name;
  row.threads = threads;
  row.h = s.h;
  row.w = s.w;
  net->eval();
  row.forward_ms_per_pair = MedianMs(o.iters, o.warmup, [&] {
                              torch::NoGradGuard no_grad;
                              auto out = net->forward(img1, img2);
                              out.conf2.sum().item<float>();  // waits for a GPU
                            }) /
                            2.0;
  row.peak_rss_mib_forward = PeakRssMib();
  // Said as soon as it is known: the LoRA step of a large model may not fit
  // in memory, and the forward figures must survive that.
  spdlog::info("bench model: {}, {} threads: forward {:.1f} ms a pair, peak RSS {:.0f} MiB", s.name, threads,
               row.forward_ms_per_pair, row.peak_rss_mib_forward);
  ASSIGN_OR_RETURN(int layers, model::ApplyLora(*net, model::LoraOptions{}));
  (void)layers;
  train::FinetuneOptions fo;
  fo.device = o.device;
  auto params = train::TrainableParameters(*net, train::Trainable::kLora);
  auto opt = train::MakeOptimizer(params, fo);
  train::PairTargets target;
  target.pts1 = torch::rand({2, s.h, s.w, 3}, device) + 0.5;
  target.pts2 = torch::rand({2, s.h, s.w, 3}, device) + 0.5;
  target.mask1 = torch::rand({2, s.h, s.w}, device) < 0.5;
  target.mask2 = torch::rand({2, s.h, s.w}, device) < 0.5;
  Status failed;
  row.lora_step_ms = MedianMs(o.iters, o.warmup, [&] {
    auto st = train::TrainStep(*net, *opt, img1, img2, target, fo, params);
    if (!st.ok()) failed = st.status();
  });
  if (!failed.ok()) return failed;
  row.peak_rss_mib_step = PeakRssMib();
  spdlog::info("bench model: {}, {} threads: LoRA step {:.1f} ms (batch 2), peak RSS {:.0f} MiB", s.name, threads,
               row.lora_step_ms, row.peak_rss_mib_step);
  return row;
}

// The released DUSt3R_ViTLarge_BaseDecoder_512_dpt at the 4:3 input the
// calibration jobs feed it (512x384).
Subject Released() {
  return {"released (ViT-L/16, ViT-B, DPT)", model::Dust3rConfig::ViTLarge512Dpt(), "", 384, 512};
}

StatusOr<std::vector<Subject>> SubjectsOf(const BenchModelOptions& o) {
  if (o.config == "released") return std::vector<Subject>{Released()};
  std::vector<Subject> subjects = {{"config-A", ConfigA(), "", 48, 64}};
  std::string tiny = FindTiny(o.tiny);
  if (!tiny.empty()) {
    ASSIGN_OR_RETURN(model::Dust3rConfig c, model::ResolveConfig(tiny, ""));
    subjects.push_back({"tiny (" + tiny + ")", c, tiny, c.img_size_h, c.img_size_w});
  } else if (!o.json) {
    std::cout << "bench model: no shipped tiny model in jobs/model/weights/, skipped\n";
  }
  return subjects;
}

int RunBenchModel(const BenchModelOptions& o) {
  if (o.iters <= 0 || o.warmup < 0 || o.threads.empty()) {
    std::cerr << "bench model: --iters must be > 0, --warmup >= 0 and --threads non-empty\n";
    return kExitUsage;
  }
  auto subjects = SubjectsOf(o);
  if (!subjects.ok()) {
    std::cerr << "bench model: " << subjects.status().message() << "\n";
    return kExitUsage;
  }
  std::vector<Row> rows;
  for (const auto& s : *subjects) {
    const size_t first = rows.size();
    for (int t : o.threads) {
      auto r = Measure(s, t, o);
      if (!r.ok()) {
        std::cerr << "bench model: " << s.name << ": " << r.status().message() << "\n";
        return kExitFailed;
      }
      r->forward_speedup = rows.size() > first ? rows[first].forward_ms_per_pair / r->forward_ms_per_pair : 1.0;
      r->step_speedup = rows.size() > first ? rows[first].lora_step_ms / r->lora_step_ms : 1.0;
      rows.push_back(*r);
    }
  }
  if (o.json) {
    nlohmann::json j = nlohmann::json::array();
    for (const auto& r : rows) {
      j.push_back({{"model", r.model},
                   {"threads", r.threads},
                   {"device", o.device},
                   {"height", r.h},
                   {"width", r.w},
                   {"forward_ms_per_pair", r.forward_ms_per_pair},
                   {"lora_step_ms_batch2", r.lora_step_ms},
                   {"forward_speedup_vs_first", r.forward_speedup},
                   {"step_speedup_vs_first", r.step_speedup},
                   {"peak_rss_mib_after_forward", r.peak_rss_mib_forward},
                   {"peak_rss_mib_after_step", r.peak_rss_mib_step}});
    }
    std::cout << j.dump() << "\n";
    return kExitOk;
  }
  std::cout << "device " << o.device << ", median of " << o.iters
            << " runs; speed-up is against the first thread count of the same model\n";
  std::cout << std::left << std::setw(44) << "model" << std::setw(9) << "threads" << std::setw(10)
            << "HxW" << std::setw(18) << "forward ms/pair" << std::setw(10) << "speed-up"
            << std::setw(22) << "LoRA step ms (bs 2)" << std::setw(10) << "speed-up"
            << "peak RSS MiB (forward, step)\n";
  for (const auto& r : rows) {
    std::cout << std::left << std::setw(44) << r.model << std::setw(9) << r.threads
              << std::setw(10) << (std::to_string(r.h) + "x" + std::to_string(r.w))
              << std::setw(18) << std::fixed << std::setprecision(2) << r.forward_ms_per_pair
              << std::setw(10) << r.forward_speedup << std::setw(22) << r.lora_step_ms
              << std::setw(10) << r.step_speedup << std::setprecision(0) << r.peak_rss_mib_forward
              << ", " << r.peak_rss_mib_step << "\n";
  }
  return kExitOk;
}

Command kBenchModel("bench model",
                    "Forward and LoRA training-step time and peak memory of config A and the shipped "
                    "tiny model, or of the released configuration",
                    [](CLI::App* app) -> RunFn {
                      auto o = std::make_shared<BenchModelOptions>();
                      app->add_option("--tiny", o->tiny,
                                      "tiny model weights (default: jobs/model/weights/*.safetensors)");
                      app->add_option("--device", o->device, "cpu, cuda, cuda:N")
                          ->capture_default_str();
                      app->add_option("--threads", o->threads, "CPU thread counts to measure")
                          ->capture_default_str();
                      app->add_option("--iters", o->iters, "timed runs per figure (median)")
                          ->capture_default_str();
                      app->add_option("--warmup", o->warmup, "untimed runs before them")
                          ->capture_default_str();
                      app->add_option("--config", o->config,
                                      "small (config A and the tiny model) or released (ViT-L/16, "
                                      "ViT-B, DPT at 512x384, random weights)")
                          ->capture_default_str()
                          ->check(CLI::IsMember({"small", "released"}));
                      app->add_flag("--json", o->json, "one JSON array on stdout");
                      return [o] { return RunBenchModel(*o); };
                    });

}  // namespace
}  // namespace fleetcal::tools
