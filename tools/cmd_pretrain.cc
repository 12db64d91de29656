// fleetcal pretrain: trains the tiny base model shipped in jobs/model/weights/
// (a small configuration of the official DUSt3R architecture) on synthetic
// day-domain segments with ground-truth point maps, and measures its pairwise
// point error on held-out segment lists (other domains: the gap that LoRA3D
// self-calibration has to close).
//
// Training pairs are frames (k, k+d) of one segment, d in [1, max_gap], in a
// random order; targets as in DUSt3R training: view 1's points in view 1's
// frame and view 2's points in view 1's frame, from GT depth and poses, valid
// where depth > 0. The loss and the optimisation step are jobs/train's
// (DUSt3R's confidence-aware regression, paper App. A.1, Eq. 11-13), with all
// base parameters trained; the reported error is Eq. 11 after Eq. 12.
// Images go through the same resize as inference (INTER_AREA to the model
// size, [-1, 1]), so the model sees at calibration what it saw in training.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <memory>
#include <random>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "common/segment_list.h"
#include "jobs/data/segment.h"
#include "jobs/model/config.h"
#include "jobs/model/dust3r.h"
#include "jobs/train/finetune.h"
#include "jobs/train/loss.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct PretrainOptions {
  std::string train_list;
  std::vector<std::string> eval_lists;
  std::string out;   // prefix: <out>.safetensors, <out>.json, <out>_curve.csv
  std::string init;  // start from these weights (resume / evaluate only)
  int steps = 3000;
  int batch = 8;
  double lr = 3e-4;
  double min_lr = 1e-6;
  int warmup = 100;
  double weight_decay = 0.05;
  double conf_alpha = 0.2;
  int width = 128;
  int height = 96;
  int max_gap = 5;
  int max_frames = 0;  // per segment, 0 = all
  int eval_pairs = 64;
  int eval_every = 500;
  int log_every = 25;
  int save_every = 0;      // also write the checkpoint every N steps (0: only at the end)
  double max_minutes = 0;  // stop early (and save) after this much training
  uint64_t seed = 0;
  int threads = 2;
  std::string device = "cpu";
  int enc_dim = 192, enc_depth = 4, enc_heads = 4;
  int dec_dim = 128, dec_depth = 3, dec_heads = 4;
};

// One frame at model resolution.
struct FrameData {
  torch::Tensor image;   // [3, h, w] RGB in [-1, 1]
  torch::Tensor points;  // [h, w, 3] GT points in this camera's frame
  torch::Tensor valid;   // [h, w] bool
  Eigen::Matrix4d world_from_cam;
};
using SegmentData = std::vector<FrameData>;

StatusOr<SegmentData> LoadSegmentData(const std::string& path, const PretrainOptions& o) {
  ASSIGN_OR_RETURN(data::Segment seg, data::ReadSegment(path));
  if (!seg.has_poses() || !seg.has_depth() || !seg.intrinsics) {
    return InvalidArgument(path + ": pretraining needs GT intrinsics, poses and depth");
  }
  const data::Intrinsics k = *seg.intrinsics;
  const double sx = double(seg.width) / o.width, sy = double(seg.height) / o.height;
  SegmentData out;
  size_t n = seg.frames.size();
  if (o.max_frames > 0) n = std::min(n, size_t(o.max_frames));
  for (size_t i = 0; i < n; ++i) {
    ASSIGN_OR_RETURN(cv::Mat rgb, data::LoadFrameRgb(seg, i));
    ASSIGN_OR_RETURN(cv::Mat depth, data::LoadFrameDepth(seg, i));
    cv::Mat small;
    cv::resize(rgb, small, cv::Size(o.width, o.height), 0, 0, cv::INTER_AREA);
    FrameData f;
    // [h, w, 3] uint8 -> [3, h, w] float in [-1, 1] (ImgNorm).
    f.image = torch::from_blob(small.data, {o.height, o.width, 3}, torch::kUInt8)
                  .permute({2, 0, 1}).to(torch::kFloat32).div(127.5).sub(1.0).contiguous();
    f.points = torch::zeros({o.height, o.width, 3});
    f.valid = torch::zeros({o.height, o.width}, torch::kBool);
    auto pa = f.points.accessor<float, 3>();
    auto va = f.valid.accessor<bool, 2>();
    for (int v = 0; v < o.height; ++v) {
      for (int u = 0; u < o.width; ++u) {
        // The source pixel under the centre of the small pixel; its own ray.
        int us = std::min(seg.width - 1, int((u + 0.5) * sx));
        int vs = std::min(seg.height - 1, int((v + 0.5) * sy));
        float z = depth.at<float>(vs, us);
        if (z <= 0) continue;
        pa[v][u][0] = float((us - k.cx) / k.fx * z);
        pa[v][u][1] = float((vs - k.cy) / k.fy * z);
        pa[v][u][2] = z;
        va[v][u] = true;
      }
    }
    f.world_from_cam = seg.world_from_cam[i];
    out.push_back(std::move(f));
  }
  if (out.size() < 2) return InvalidArgument(path + ": needs at least 2 frames");
  return out;
}

StatusOr<std::vector<SegmentData>> LoadList(const std::string& list, const PretrainOptions& o) {
  ASSIGN_OR_RETURN(auto entries, ReadSegmentList(list));
  std::vector<SegmentData> segs;
  for (const auto& e : entries) {
    auto s = LoadSegmentData(e.path, o);
    if (!s.ok()) return s.status().WithContext(list + ":" + std::to_string(e.line));
    segs.push_back(std::move(*s));
  }
  if (segs.empty()) return InvalidArgument(list + ": no segments");
  return segs;
}

struct PairBatch {
  torch::Tensor img1, img2;  // [B, 3, h, w]
  torch::Tensor gt1, gt2;    // [B, h, w, 3], both in view 1's frame
  torch::Tensor valid1, valid2;  // [B, h, w]
};

PairBatch MakeBatch(const std::vector<SegmentData>& segs, std::mt19937_64& rng, int batch, int max_gap) {
  std::vector<torch::Tensor> i1, i2, g1, g2, v1, v2;
  for (int b = 0; b < batch; ++b) {
    const SegmentData& s = segs[rng() % segs.size()];
    int gap = 1 + int(rng() % uint64_t(std::min<int>(max_gap, int(s.size()) - 1)));
    int a = int(rng() % uint64_t(s.size() - size_t(gap)));
    int c = a + gap;
    if (rng() & 1) std::swap(a, c);
    const FrameData& fa = s[size_t(a)];
    const FrameData& fc = s[size_t(c)];
    Eigen::Matrix4f a_from_c = (fa.world_from_cam.inverse() * fc.world_from_cam).cast<float>();
    torch::Tensor r = torch::from_blob(a_from_c.data(), {4, 4}, torch::kFloat32).t().clone();  // row-major
    torch::Tensor pts2 = torch::matmul(fc.points, r.slice(0, 0, 3).slice(1, 0, 3).t()) + r.slice(0, 0, 3).select(1, 3);
    i1.push_back(fa.image);
    i2.push_back(fc.image);
    g1.push_back(fa.points);
    g2.push_back(pts2);
    v1.push_back(fa.valid);
    v2.push_back(fc.valid);
  }
  return {torch::stack(i1), torch::stack(i2), torch::stack(g1), torch::stack(g2), torch::stack(v1), torch::stack(v2)};
}

train::PairTargets Targets(const PairBatch& b) { return {b.gt1, b.gt2, b.valid1, b.valid2}; }

PairBatch ToDevice(const PairBatch& b, const torch::Device& d) {
  return {b.img1.to(d), b.img2.to(d), b.gt1.to(d), b.gt2.to(d), b.valid1.to(d), b.valid2.to(d)};
}

// The pairwise point error (Eq. 11 after Eq. 12) over a fixed set of pairs.
double Evaluate(model::Dust3rImpl& net, const std::vector<SegmentData>& segs, const PretrainOptions& o,
                const torch::Device& device) {
  torch::NoGradGuard no_grad;
  net.eval();
  std::mt19937_64 rng(12345);  // the same pairs for every model
  double sum = 0;
  int n = 0;
  for (int done = 0; done < o.eval_pairs; done += o.batch) {
    int b = std::min(o.batch, o.eval_pairs - done);
    PairBatch batch = ToDevice(MakeBatch(segs, rng, b, o.max_gap), device);
    auto out = net.forward(batch.img1, batch.img2);
    sum += train::RegressionError(out, Targets(batch)) * b;  // Eq. 11 after Eq. 12
    n += b;
  }
  net.train();
  return sum / std::max(n, 1);
}

model::Dust3rConfig TinyConfig(const PretrainOptions& o) {
  model::Dust3rConfig c;
  c.img_size_h = o.height;
  c.img_size_w = o.width;
  c.enc_embed_dim = o.enc_dim;
  c.enc_depth = o.enc_depth;
  c.enc_num_heads = o.enc_heads;
  c.dec_embed_dim = o.dec_dim;
  c.dec_depth = o.dec_depth;
  c.dec_num_heads = o.dec_heads;
  c.head_type = model::HeadType::kLinear;
  return c;
}

std::string CommandLine(const PretrainOptions& o) {
  std::ostringstream s;
  s << "fleetcal pretrain --train " << o.train_list;
  for (const auto& e : o.eval_lists) s << " --eval " << e;
  s << " --out " << o.out << " --steps " << o.steps << " --batch " << o.batch << " --lr " << o.lr
    << " --warmup " << o.warmup << " --size " << o.width << "x" << o.height << " --max-gap " << o.max_gap
    << " --seed " << o.seed << " --threads " << o.threads << " --enc " << o.enc_dim << "/" << o.enc_depth << "/"
    << o.enc_heads << " --dec " << o.dec_dim << "/" << o.dec_depth << "/" << o.dec_heads;
  if (o.max_frames > 0) s << " --max-frames " << o.max_frames;
  s << " --eval-pairs " << o.eval_pairs << " --eval-every " << o.eval_every;
  if (!o.init.empty()) s << " --init " << o.init;
  if (o.max_minutes > 0) s << " --max-minutes " << o.max_minutes;
  if (o.save_every > 0) s << " --save-every " << o.save_every;
  return s.str();
}

int RunPretrain(PretrainOptions o) {
  torch::set_num_threads(std::max(1, o.threads));
  torch::manual_seed(o.seed);
  auto device = model::ParseDevice(o.device);
  if (!device.ok()) {
    std::cerr << "pretrain: " << device.status().message() << "\n";
    return kExitUsage;
  }
  std::shared_ptr<model::Dust3rImpl> net;
  if (!o.init.empty()) {
    auto loaded = model::LoadModel(o.init, "", "cpu");
    if (!loaded.ok()) {
      spdlog::error("pretrain: {}", loaded.status().ToString());
      return kExitUsage;
    }
    net = *loaded;
  } else {
    model::Dust3rConfig config = TinyConfig(o);
    if (auto st = config.Check(); !st.ok()) {
      std::cerr << "pretrain: " << st.message() << "\n";
      return kExitUsage;
    }
    net = std::make_shared<model::Dust3rImpl>(config);
  }
  net->to(*device);
  net->train();
  int64_t n_params = 0;
  for (const auto& p : net->UniqueParameters()) n_params += p.numel();
  spdlog::info("pretrain: {} parameters; {}", n_params, CommandLine(o));

  std::vector<SegmentData> train;
  if (o.steps > 0) {
    auto t = LoadList(o.train_list, o);
    if (!t.ok()) {
      spdlog::error("pretrain: {}", t.status().ToString());
      return kExitUsage;
    }
    train = std::move(*t);
  }
  std::vector<std::pair<std::string, std::vector<SegmentData>>> evals;
  for (const auto& list : o.eval_lists) {
    auto e = LoadList(list, o);
    if (!e.ok()) {
      spdlog::error("pretrain: {}", e.status().ToString());
      return kExitUsage;
    }
    evals.emplace_back(list, std::move(*e));
  }
  std::ofstream curve;
  if (!o.out.empty() && o.steps > 0) {
    curve.open(o.out + "_curve.csv");
    curve << "step,seconds,lr,loss";
    for (const auto& e : evals) curve << ",eval:" << e.first;
    curve << "\n";
  }
  auto eval_all = [&](int step, double secs, double lr, double loss) {
    std::ostringstream line;
    line << step << "," << secs << "," << lr << "," << loss;
    for (const auto& [name, segs] : evals) {
      double err = Evaluate(*net, segs, o, *device);
      spdlog::info("pretrain: step {} eval {}: pairwise point error {:.4f}", step, name, err);
      std::cout << "eval\t" << step << "\t" << name << "\t" << err << "\n";
      line << "," << err;
    }
    if (curve.is_open()) curve << line.str() << "\n" << std::flush;
  };

  // Full training through the fine-tuning step of jobs/train (DUSt3R's
  // confidence-aware loss, Eq. 11-13), with a warmup + cosine schedule here.
  train::FinetuneOptions fo;
  fo.trainable = train::Trainable::kAll;
  fo.lr = o.lr;
  fo.weight_decay = o.weight_decay;
  fo.grad_clip = 1.0;
  fo.loss.alpha = o.conf_alpha;
  fo.device = o.device;
  const std::vector<torch::Tensor> params = train::TrainableParameters(*net, train::Trainable::kAll);
  auto opt_ptr = train::MakeOptimizer(params, fo);
  torch::optim::AdamW& opt = *opt_ptr;
  // The checkpoint of `steps` steps (config in the metadata and beside it).
  auto save = [&](int steps) -> Status {
    net->to(torch::kCPU);
    std::map<std::string, std::string> meta = {{"fleetcal_pretrain_steps", std::to_string(steps)},
                                               {"fleetcal_pretrain_command", CommandLine(o)}};
    Status st = model::SaveCheckpoint(*net, o.out + ".safetensors", meta);
    net->to(*device);
    if (st.ok()) std::ofstream(o.out + ".json") << net->config().ToJson() << "\n";
    return st;
  };
  std::mt19937_64 rng(o.seed);
  const auto t0 = std::chrono::steady_clock::now();
  double data_secs = 0, step_secs = 0;  // where the training time goes
  double loss_acc = 0;
  int acc_n = 0, step = 0;
  for (step = 0; step < o.steps; ++step) {
    double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (o.max_minutes > 0 && secs > o.max_minutes * 60) {
      spdlog::warn("pretrain: time budget of {} min reached at step {}", o.max_minutes, step);
      break;
    }
    // Linear warmup, then cosine to min_lr (over the planned steps).
    double lr = step < o.warmup ? o.lr * (step + 1) / o.warmup
                                : o.min_lr + 0.5 * (o.lr - o.min_lr) *
                                                 (1 + std::cos(M_PI * (step - o.warmup) / std::max(1, o.steps - o.warmup)));
    for (auto& g : opt.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    if (step % o.eval_every == 0) eval_all(step, secs, lr, acc_n ? loss_acc / acc_n : NAN);
    auto td = std::chrono::steady_clock::now();
    PairBatch b = ToDevice(MakeBatch(train, rng, o.batch, o.max_gap), *device);
    auto ts = std::chrono::steady_clock::now();
    auto loss = train::TrainStep(*net, opt, b.img1, b.img2, Targets(b), fo, params);
    data_secs += std::chrono::duration<double>(ts - td).count();
    step_secs += std::chrono::duration<double>(std::chrono::steady_clock::now() - ts).count();
    if (!loss.ok()) {
      spdlog::error("pretrain: step {}: {}", step, loss.status().ToString());
      return kExitFailed;
    }
    loss_acc += *loss;
    ++acc_n;
    if ((step + 1) % o.log_every == 0) {
      spdlog::info("pretrain: step {} lr {:.2e} loss {:.4f} ({:.1f} s; batches {:.1f} s, forward/backward/step {:.1f} s)",
                   step + 1, lr, loss_acc / acc_n, secs, data_secs, step_secs);
      if (curve.is_open()) curve << step + 1 << "," << secs << "," << lr << "," << loss_acc / acc_n
                                 << std::string(evals.size(), ',') << "\n" << std::flush;
      loss_acc = 0;
      acc_n = 0;
    }
    if (o.save_every > 0 && !o.out.empty() && (step + 1) % o.save_every == 0) {
      if (auto st = save(step + 1); !st.ok()) spdlog::warn("pretrain: checkpoint at step {}: {}", step + 1, st.ToString());
    }
  }
  double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  eval_all(step, secs, 0, acc_n ? loss_acc / acc_n : NAN);
  if (!o.out.empty() && o.steps > 0) {
    if (auto st = save(step); !st.ok()) {
      spdlog::error("pretrain: {}", st.ToString());
      return kExitFailed;
    }
    spdlog::info("pretrain: wrote {}.safetensors and {}.json after {} steps, {:.0f} s", o.out, o.out, step, secs);
  }
  return kExitOk;
}

bool ParseTriple(const std::string& s, int* a, int* b, int* c) {
  char x = 0, y = 0;
  std::istringstream in(s);
  return bool(in >> *a >> x >> *b >> y >> *c) && x == '/' && y == '/';
}

Command kPretrain("pretrain", "Train the tiny DUSt3R base model on synthetic segments with GT point maps",
                  [](CLI::App* app) -> RunFn {
                    auto o = std::make_shared<PretrainOptions>();
                    auto size = std::make_shared<std::string>("128x96");
                    auto enc = std::make_shared<std::string>("192/4/4");
                    auto dec = std::make_shared<std::string>("128/3/4");
                    app->add_option("--train", o->train_list, "segment list to train on");
                    app->add_option("--eval", o->eval_lists, "segment lists to measure (repeatable)");
                    app->add_option("--out", o->out, "output prefix (.safetensors, .json, _curve.csv)");
                    app->add_option("--init", o->init, "start from these weights");
                    app->add_option("--steps", o->steps, "optimizer steps (0: evaluate only)")->capture_default_str();
                    app->add_option("--batch", o->batch, "pairs per step")->capture_default_str();
                    app->add_option("--lr", o->lr, "peak learning rate")->capture_default_str();
                    app->add_option("--warmup", o->warmup, "linear warmup steps")->capture_default_str();
                    app->add_option("--size", *size, "model input WxH")->capture_default_str();
                    app->add_option("--max-gap", o->max_gap, "largest frame gap of a pair")->capture_default_str();
                    app->add_option("--max-frames", o->max_frames, "frames per segment (0 all)")->capture_default_str();
                    app->add_option("--eval-pairs", o->eval_pairs, "pairs per evaluation")->capture_default_str();
                    app->add_option("--eval-every", o->eval_every, "steps between evaluations")->capture_default_str();
                    app->add_option("--max-minutes", o->max_minutes, "stop training after this long")->capture_default_str();
                    app->add_option("--save-every", o->save_every, "also write the checkpoint every N steps (0: at the end)")
                        ->capture_default_str();
                    app->add_option("--log-every", o->log_every, "steps between loss lines")->capture_default_str();
                    app->add_option("--seed", o->seed, "seed")->capture_default_str();
                    app->add_option("--threads", o->threads, "torch threads")->capture_default_str();
                    app->add_option("--device", o->device, "cpu or cuda:N")->capture_default_str();
                    app->add_option("--enc", *enc, "encoder dim/depth/heads")->capture_default_str();
                    app->add_option("--dec", *dec, "decoder dim/depth/heads")->capture_default_str();
                    return [o, size, enc, dec]() -> int {
                      char x = 0;
                      std::istringstream in(*size);
                      if (!(in >> o->width >> x >> o->height) || x != 'x' ||
                          !ParseTriple(*enc, &o->enc_dim, &o->enc_depth, &o->enc_heads) ||
                          !ParseTriple(*dec, &o->dec_dim, &o->dec_depth, &o->dec_heads)) {
                        std::cerr << "pretrain: bad --size, --enc or --dec\n";
                        return kExitUsage;
                      }
                      if (o->steps > 0 && o->train_list.empty()) {
                        std::cerr << "pretrain: --train is required when --steps > 0\n";
                        return kExitUsage;
                      }
                      if (o->batch < 1 || o->max_gap < 1 || o->eval_every < 1 || o->log_every < 1 || o->save_every < 0) {
                        std::cerr << "pretrain: --batch, --max-gap, --eval-every and --log-every must be >= 1, "
                                     "--save-every >= 0\n";
                        return kExitUsage;
                      }
                      return RunPretrain(*o);
                    };
                  });

}  // namespace
}  // namespace fleetcal::tools
