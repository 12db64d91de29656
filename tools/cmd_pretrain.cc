// fleetcal pretrain: trains the tiny base model shipped in jobs/model/weights/
// (a small configuration of the official DUSt3R architecture) on synthetic
// segments with ground-truth point maps, and measures it on held-out segment
// lists during training.
//
// Training pairs are frames (k, k+d) of one segment, d drawn by GapSampler
// (toward the large gaps the jobs' pair graphs use), in a random order;
// targets as in DUSt3R training: view 1's points in view 1's frame and view
// 2's points in view 1's frame, from GT depth and poses, valid where depth > 0.
// Frames come through the jobs' own loader (tools/pretrain_pairs.h), so the
// model trains on exactly what calibrate and evaluate feed it. The losses and
// the optimisation steps are jobs/train's, all base parameters trained, by
// --objective:
//   3d        DUSt3R's confidence-aware regression (paper App. A.1, Eq.
//             11-13; train::TrainStep);
//   croco     cross-view completion: view 1's patches masked at --mask-ratio
//             and rebuilt from view 2 by a pixel head (train::CompletionStep);
//   3d+croco  both in one AdamW step: the 3D loss of the pair plus
//             --croco-weight times the completion loss of its masked copy
//             (train::JointStep), so the decoder keeps the partner while it
//             learns 3D (a 3D run after croco forgets it: training/c3d1).
// Held-out figures per list: the point error and the motion ratio (3d), the
// completion loss with the partner and with a stranger (croco), all four
// (3d+croco).
//
// A run is resumable: every --save-every steps it writes the weights
// (<out>.safetensors, config in <out>.json), the AdamW state
// (<out>.optim.pt), the completion head (<out>.completion_head.pt, croco and
// 3d+croco) and the step (<out>.state.json); --resume continues from them
// with the same warm-up + cosine schedule over --steps, appending to
// <out>_curve.csv.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <memory>
#include <random>
#include <sstream>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "common/fs.h"
#include "jobs/model/config.h"
#include "jobs/model/dust3r.h"
#include "jobs/train/finetune.h"
#include "jobs/train/loss.h"
#include "tools/command.h"
#include "tools/pretrain_checkpoint.h"
#include "tools/pretrain_options.h"
#include "tools/pretrain_pairs.h"

namespace fleetcal::tools {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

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

// Warm-up (linear) then cosine from lr to min_lr over the planned steps.
double ScheduledLr(const PretrainOptions& o, int step) {
  if (step < o.warmup) return o.lr * (step + 1) / o.warmup;
  const double t = double(step - o.warmup) / std::max(1, o.steps - o.warmup);
  return o.min_lr + 0.5 * (o.lr - o.min_lr) * (1 + std::cos(M_PI * std::min(1.0, t)));
}

// The held-out measurement at one step: the mean point error over the fixed
// pairs of every eval gap (both views), and view 2's error over the motion-
// blind one at gaps of 10 and more (below 1: the model sees motion).
struct EvalFigures {
  double error = 0;
  double motion_ratio = NAN;
  std::vector<GapErrors> per_gap;
};

EvalFigures EvaluateList(model::Dust3rImpl& net, const std::vector<CompactSegment>& segs, const PretrainOptions& o,
                         const torch::Device& device) {
  auto per_gap = MeasureAtGaps(net, segs, o.eval_gaps, o.eval_pairs, o.order, o.batch, device);
  EvalFigures f;
  double err = 0, v2 = 0, blind = 0;
  int n = 0;
  for (const auto& g : per_gap) {
    err += (g.view1 + g.view2) / 2 * g.pairs;
    n += g.pairs;
    if (g.gap >= 10) {
      v2 += g.view2 * g.pairs;
      blind += g.view2_no_motion * g.pairs;
    }
  }
  f.error = n ? err / n : NAN;
  if (blind > 0) f.motion_ratio = v2 / blind;
  f.per_gap = std::move(per_gap);
  return f;
}

// One pretraining run in this process: the model, its data, where its curve
// goes, its optimizer and where the steps stand. Built by the stages below in
// order (each a function), then trained by TrainRun.
struct PretrainRun {
  explicit PretrainRun(PretrainOptions options, torch::Device dev)
      : o(std::move(options)), device(dev), files(o.out) {}
  PretrainOptions o;
  torch::Device device;
  CheckpointFiles files;
  ResumeState resume;
  std::shared_ptr<model::Dust3rImpl> net;
  std::vector<CompactSegment> train;
  std::vector<std::pair<std::string, std::vector<CompactSegment>>> evals;  // list name, its segments
  std::ofstream curve;  // closed: no curve is written
  train::FinetuneOptions fo;
  std::vector<torch::Tensor> params;
  train::CompletionHead head{nullptr};  // croco and 3d+croco
  std::unique_ptr<torch::optim::AdamW> opt;
};

// The starting weights: the saved run's (--resume, with its step), --init's,
// or a new model of the command line's configuration.
Status LoadStartingModel(PretrainRun& run) {
  const PretrainOptions& o = run.o;
  std::string weights = o.init;
  if (o.resume) {
    StatusOr<ResumeState> resume = ReadResumeState(o);
    if (!resume.ok()) return resume.status().WithContext("--resume");
    run.resume = *resume;
    weights = run.files.weights;
  }
  if (!weights.empty()) {
    ASSIGN_OR_RETURN(run.net, model::LoadModel(weights, "", "cpu"));
    if (o.size_given && !o.resume) {
      RETURN_IF_ERROR(run.net->SetInputSize(o.height, o.width)
                          .WithContext("--size " + std::to_string(o.width) + "x" + std::to_string(o.height)));
    }
  } else {
    model::Dust3rConfig config = TinyConfig(o);
    RETURN_IF_ERROR(config.Check());
    run.net = std::make_shared<model::Dust3rImpl>(config);
  }
  // The command line the checkpoint records names the model's own input and
  // shape, so that it restarts the same model (--init's, at its size).
  const model::Dust3rConfig& mc = run.net->config();
  run.o.width = mc.img_size_w;
  run.o.height = mc.img_size_h;
  run.o.enc_dim = mc.enc_embed_dim;
  run.o.enc_depth = mc.enc_depth;
  run.o.enc_heads = mc.enc_num_heads;
  run.o.dec_dim = mc.dec_embed_dim;
  run.o.dec_depth = mc.dec_depth;
  run.o.dec_heads = mc.dec_num_heads;
  run.net->to(run.device);
  run.net->train();
  int64_t n_params = 0;
  for (const auto& p : run.net->UniqueParameters()) n_params += p.numel();
  spdlog::info("pretrain: {} parameters; {}{}", n_params, CommandLine(o),
               o.resume ? " (resuming at step " + std::to_string(run.resume.step) + ")" : "");
  return Status::Ok();
}

// The training segments (none when no step is left) and the held-out lists,
// at the model's size.
Status LoadSegments(PretrainRun& run) {
  const PretrainOptions& o = run.o;
  const model::Dust3rConfig& mc = run.net->config();
  const int image_size = std::max(mc.img_size_w, mc.img_size_h);
  const auto t_load = Clock::now();
  if (o.steps > run.resume.step) {
    ASSIGN_OR_RETURN(run.train, LoadCompactList(o.train_list, image_size, mc.patch_size, {0, o.max_frames}, o.threads));
  }
  for (const auto& list : o.eval_lists) {
    ASSIGN_OR_RETURN(auto segments, LoadCompactList(list, image_size, mc.patch_size, {0, o.max_frames}, o.threads));
    run.evals.emplace_back(list, std::move(segments));
  }
  size_t frames = 0;
  for (const auto& s : run.train) frames += s.frames.size();
  spdlog::info("pretrain: {} training segments ({} frames) and {} held-out lists loaded in {:.1f} s",
               run.train.size(), frames, run.evals.size(),
               std::chrono::duration<double>(Clock::now() - t_load).count());
  return Status::Ok();
}

// The curve's columns after step, seconds and lr: the mean loss (for
// 3d+croco also its two terms), then per held-out list the 3D figures (3d,
// 3d+croco) and the completion figures (croco, 3d+croco).
std::vector<std::string> CurveColumns(const PretrainRun& run) {
  const PretrainOptions& o = run.o;
  std::vector<std::string> columns = {"loss"};
  if (o.joint()) columns.insert(columns.end(), {"loss_3d", "loss_completion"});
  for (const auto& e : run.evals) {
    if (o.regression()) columns.insert(columns.end(), {"eval:" + e.first, "motion:" + e.first});
    if (o.completion()) columns.insert(columns.end(), {"completion:" + e.first, "stranger:" + e.first});
  }
  return columns;
}

// <out>_curve.csv: appended to when resuming a run that has one, else new
// with its header (CurveColumns).
Status OpenCurve(PretrainRun& run) {
  const PretrainOptions& o = run.o;
  if (o.out.empty() || o.steps <= 0) return Status::Ok();
  if (auto parent = fs::path(o.out).parent_path(); !parent.empty()) RETURN_IF_ERROR(MakeDirs(parent.string()));
  const bool append = o.resume && fs::exists(run.files.curve);
  run.curve.open(run.files.curve, append ? std::ios::app : std::ios::trunc);
  if (!run.curve) return IoError("cannot write " + run.files.curve);
  if (!append) {
    run.curve << "step,seconds,lr";
    for (const auto& column : CurveColumns(run)) run.curve << "," << column;
    run.curve << "\n";
  }
  return Status::Ok();
}

// Every base parameter (and, for croco and 3d+croco, the completion head's)
// under one AdamW; a resumed run reloads the head and the optimizer state it
// saved, a new one starts from --init-head's head when given.
Status MakeRunOptimizer(PretrainRun& run) {
  const PretrainOptions& o = run.o;
  run.fo.trainable = train::Trainable::kAll;
  run.fo.lr = o.lr;
  run.fo.weight_decay = o.weight_decay;
  run.fo.grad_clip = 1.0;
  run.fo.loss.alpha = o.conf_alpha;
  run.fo.device = o.device;
  run.params = train::TrainableParameters(*run.net, train::Trainable::kAll);
  if (o.completion()) {
    const model::Dust3rConfig& mc = run.net->config();
    run.head = train::CompletionHead(mc.dec_embed_dim, mc.patch_size);
    if (o.resume)
      RETURN_IF_ERROR(LoadArchive(*run.head, run.files.completion_head, run.device)
                          .WithContext("--resume: completion head"));
    else if (!o.init_head.empty())
      RETURN_IF_ERROR(LoadArchive(*run.head, o.init_head, run.device).WithContext("--init-head"));
    run.head->to(run.device);
    for (const auto& p : run.head->parameters()) run.params.push_back(p);
  }
  run.opt = train::MakeOptimizer(run.params, run.fo);
  if (o.resume)
    RETURN_IF_ERROR(LoadArchive(*run.opt, run.files.optimizer, run.device).WithContext("--resume: optimizer state"));
  return Status::Ok();
}

// The mean loss of the steps since the last curve row (for 3d+croco, also
// its two terms).
struct LossSums {
  double total = 0, regression = 0, completion = 0;
  int steps = 0;
  // The curve's loss columns: the mean total, and its terms when `joint`.
  std::string Columns(bool joint) const {
    std::ostringstream s;
    s << (steps ? total / steps : NAN);
    if (joint) s << "," << (steps ? regression / steps : NAN) << "," << (steps ? completion / steps : NAN);
    return s.str();
  }
};

// The held-out measurement at `step`: log and stdout lines per list and
// figure kind, and one curve row with the step's lr and mean losses.
void EvaluateHeldOut(PretrainRun& run, int step, double secs, double lr, const LossSums& losses) {
  const PretrainOptions& o = run.o;
  std::ostringstream line;
  line << step << "," << secs << "," << lr << "," << losses.Columns(o.joint());
  for (const auto& [name, segs] : run.evals) {
    if (o.regression()) {
      EvalFigures f = EvaluateList(*run.net, segs, o, run.device);
      spdlog::info("pretrain: step {} eval {}: point error {:.4f}, view-2 error / motion-blind (gaps >= 10) {:.3f}",
                   step, name, f.error, f.motion_ratio);
      std::cout << "eval\t" << step << "\t" << name << "\t" << f.error << "\t" << f.motion_ratio << "\n";
      for (const GapErrors& g : f.per_gap)
        spdlog::info("pretrain: step {} eval {} gap {}: motion length off by {:.3f} (a typical-length guess: {:.3f}), "
                     "correlation with the true length {:.2f} ({} pairs)",
                     step, name, g.gap, g.motion.error, g.motion.guess_error, g.motion.correlation, g.motion.pairs);
      line << "," << f.error << "," << f.motion_ratio;
    }
    if (o.completion()) {
      CompletionFigures c = MeasureCompletion(*run.net, *run.head, segs, o.eval_gaps, o.eval_pairs, o.order, o.batch,
                                              o.mask_ratio, run.device);
      spdlog::info("pretrain: step {} eval {}: completion loss {:.4f} with the partner, {:.4f} with a stranger", step,
                   name, c.with_partner, c.with_stranger);
      std::cout << (o.regression() ? "completion\t" : "eval\t") << step << "\t" << name << "\t" << c.with_partner
                << "\t" << c.with_stranger << "\n";
      line << "," << c.with_partner << "," << c.with_stranger;
    }
  }
  if (run.curve.is_open()) run.curve << line.str() << "\n" << std::flush;
}

// Where the training time of this process goes.
struct StepTimes {
  double batches = 0;  // drawing and assembling pairs
  double steps = 0;    // forward, backward, optimizer step
};

// One optimizer step on a fresh batch of pairs (masked for the completion
// loss with masks from `rng` too): adds its losses to `sums`.
Status TrainOneStep(PretrainRun& run, std::mt19937_64& rng, StepTimes* times, LossSums* sums) {
  const PretrainOptions& o = run.o;
  auto td = Clock::now();
  std::vector<PairRef> pairs;
  for (int b = 0; b < o.batch; ++b) pairs.push_back(SamplePair(run.train, o.gaps, o.order, rng));
  PairBatch b = MakePairBatch(run.train, pairs, run.device);
  auto ts = Clock::now();
  torch::Tensor visible;
  if (o.completion()) {
    const int patch = run.net->config().patch_size;
    const int64_t patches = (b.img1.size(2) / patch) * (b.img1.size(3) / patch);
    visible = train::SampleVisiblePatches(b.img1.size(0), patches, o.mask_ratio, rng);
  }
  train::JointLoss loss;
  if (o.joint()) {
    train::JointOptions jo{run.fo.loss, o.croco_weight, run.fo.grad_clip};
    ASSIGN_OR_RETURN(loss, train::JointStep(*run.net, *run.head, *run.opt, b.img1, b.img2, b.target, visible, jo,
                                            run.params));
  } else if (o.completion()) {
    ASSIGN_OR_RETURN(loss.total, train::CompletionStep(*run.net, *run.head, *run.opt, b.img1, b.img2, visible,
                                                       run.params, run.fo.grad_clip));
  } else {
    ASSIGN_OR_RETURN(loss.total, train::TrainStep(*run.net, *run.opt, b.img1, b.img2, b.target, run.fo, run.params));
  }
  times->batches += std::chrono::duration<double>(ts - td).count();
  times->steps += std::chrono::duration<double>(Clock::now() - ts).count();
  sums->total += loss.total;
  sums->regression += loss.regression;
  sums->completion += loss.completion;
  ++sums->steps;
  return Status::Ok();
}

// The schedule's remaining steps (or until --max-minutes), with held-out
// measurements, loss lines and checkpoints on their periods, then the last
// measurement and checkpoint.
int TrainRun(PretrainRun& run) {
  const PretrainOptions& o = run.o;
  const ResumeState& resume = run.resume;
  // A resumed run draws other pairs than the steps before it did.
  std::mt19937_64 rng(o.seed + 0x9E3779B97F4A7C15ULL * uint64_t(resume.step));
  const auto t0 = Clock::now();
  auto elapsed = [&] { return resume.seconds + std::chrono::duration<double>(Clock::now() - t0).count(); };
  StepTimes times;
  // The completion head for SaveRun, null for a 3D run (an empty holder's get() throws).
  train::CompletionHeadImpl* head = run.head ? run.head.get() : nullptr;
  LossSums losses;
  const bool joint = o.joint();
  int step = resume.step;
  for (; step < o.steps; ++step) {
    if (o.max_minutes > 0 && elapsed() - resume.seconds > o.max_minutes * 60) {
      spdlog::warn("pretrain: time budget of {} min reached at step {}", o.max_minutes, step);
      break;
    }
    const double lr = ScheduledLr(o, step);
    for (auto& g : run.opt->param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    if (step % o.eval_every == 0 && !(o.resume && step == resume.step))
      EvaluateHeldOut(run, step, elapsed(), lr, losses);
    if (Status st = TrainOneStep(run, rng, &times, &losses); !st.ok()) {
      spdlog::error("pretrain: step {}: {}", step, st.ToString());
      return kExitFailed;
    }
    if ((step + 1) % o.log_every == 0) {
      std::ostringstream terms;
      if (joint)
        terms << std::fixed << std::setprecision(4) << " (3d " << losses.regression / losses.steps << ", completion "
              << losses.completion / losses.steps << ")";
      spdlog::info("pretrain: step {} lr {:.2e} loss {:.4f}{} ({:.1f} s; batches {:.1f} s, forward/backward/step "
                   "{:.1f} s)",
                   step + 1, lr, losses.total / losses.steps, terms.str(), elapsed(), times.batches, times.steps);
      if (run.curve.is_open())
        run.curve << step + 1 << "," << elapsed() << "," << lr << "," << losses.Columns(joint)
                  << std::string(CurveColumns(run).size() - (joint ? 3 : 1), ',') << "\n"
                  << std::flush;
      losses = LossSums();
    }
    if (o.save_every > 0 && !o.out.empty() && (step + 1) % o.save_every == 0) {
      if (auto st = SaveRun(*run.net, head, *run.opt, o, step + 1, elapsed(), run.device); !st.ok())
        spdlog::warn("pretrain: checkpoint at step {}: {}", step + 1, st.ToString());
    }
  }
  EvaluateHeldOut(run, step, elapsed(), 0, losses);
  if (!o.out.empty() && o.steps > 0) {
    if (auto st = SaveRun(*run.net, head, *run.opt, o, step, elapsed(), run.device); !st.ok()) {
      spdlog::error("pretrain: {}", st.ToString());
      return kExitFailed;
    }
    spdlog::info("pretrain: wrote {} (step {} of {}, {:.0f} s of training in all)", run.files.weights, step, o.steps,
                 elapsed());
  }
  return kExitOk;
}

int RunPretrain(PretrainOptions o) {
  torch::set_num_threads(std::max(1, o.threads));
  // AdamW's second moments of small gradients fall below float's normal range,
  // and x86 arithmetic on subnormals is tens of times slower: flush them to 0.
  at::globalContext().setFlushDenormal(true);
  torch::manual_seed(o.seed);
  auto device = model::ParseDevice(o.device);
  if (!device.ok()) {
    std::cerr << "pretrain: " << device.status().message() << "\n";
    return kExitUsage;
  }
  PretrainRun run(std::move(o), *device);
  for (Status (*stage)(PretrainRun&) : {LoadStartingModel, LoadSegments, OpenCurve, MakeRunOptimizer}) {
    if (Status st = stage(run); !st.ok()) {
      spdlog::error("pretrain: {}", st.ToString());
      return kExitUsage;
    }
  }
  return TrainRun(run);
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
                    app->add_option("--eval", o->eval_lists, "held-out segment lists to measure (repeatable)");
                    app->add_option("--out", o->out,
                                    "output prefix (.safetensors, .json, .optim.pt, .state.json, _curve.csv)");
                    app->add_option("--init", o->init, "start a new run from these weights");
                    app->add_option("--init-head", o->init_head,
                                    "croco, 3d+croco: start a new run from this completion head (a run's "
                                    "<out>.completion_head.pt; default a fresh one)");
                    app->add_flag("--resume", o->resume, "continue the run saved at --out (weights, optimizer, step)");
                    app->add_option("--steps", o->steps, "planned optimizer steps of the schedule (0: evaluate only)")
                        ->capture_default_str();
                    app->add_option("--batch", o->batch, "pairs per step")->capture_default_str();
                    app->add_option("--lr", o->lr, "peak learning rate")->capture_default_str();
                    app->add_option("--min-lr", o->min_lr, "learning rate at the end of the cosine")
                        ->capture_default_str();
                    app->add_option("--warmup", o->warmup, "linear warmup steps")->capture_default_str();
                    app->add_option("--weight-decay", o->weight_decay, "AdamW weight decay (matrices only)")
                        ->capture_default_str();
                    app->add_option("--conf-alpha", o->conf_alpha, "Eq. 13's alpha: C * l_regr - alpha * log C")
                        ->capture_default_str();
                    auto* size_option =
                        app->add_option("--size", *size,
                                        "model input WxH (a new model; with --init, the loaded weights are "
                                        "trained at this input: RoPE has no grid size)")
                            ->capture_default_str();
                    app->add_option("--min-gap", o->gaps.min_gap, "smallest frame gap of a pair")->capture_default_str();
                    app->add_option("--max-gap", o->gaps.max_gap, "largest frame gap of a pair")->capture_default_str();
                    app->add_option("--gap-power", o->gaps.power, "gap d drawn with weight d^power")
                        ->capture_default_str();
                    app->add_option("--order", o->order_name,
                                    "view 1 of a pair: random (either frame) or time (the earlier one)")
                        ->capture_default_str();
                    app->add_option("--max-frames", o->max_frames, "frames per segment (0 all)")->capture_default_str();
                    app->add_option("--eval-gaps", o->eval_gaps, "frame gaps of the held-out pairs")
                        ->delimiter(',')
                        ->capture_default_str();
                    app->add_option("--eval-pairs", o->eval_pairs, "held-out pairs per gap")->capture_default_str();
                    app->add_option("--eval-every", o->eval_every, "steps between evaluations")->capture_default_str();
                    app->add_option("--max-minutes", o->max_minutes, "stop training after this long")
                        ->capture_default_str();
                    app->add_option("--save-every", o->save_every, "write the checkpoint every N steps (0: at the end)")
                        ->capture_default_str();
                    app->add_option("--log-every", o->log_every, "steps between loss lines")->capture_default_str();
                    app->add_option("--seed", o->seed, "seed")->capture_default_str();
                    app->add_option("--threads", o->threads, "torch threads (and frame-loading threads)")
                        ->capture_default_str();
                    app->add_option("--device", o->device, "cpu or cuda:N")->capture_default_str();
                    app->add_option("--enc", *enc, "encoder dim/depth/heads (a new model)")->capture_default_str();
                    app->add_option("--dec", *dec, "decoder dim/depth/heads (a new model)")->capture_default_str();
                    app->add_option("--objective", o->objective,
                                    "3d (DUSt3R's confidence-aware loss), croco (cross-view completion: rebuild "
                                    "view 1's masked patches from view 2, CroCo's pretraining) or 3d+croco (one "
                                    "step on the 3D loss of each pair plus --croco-weight x the completion loss "
                                    "of its masked copy)")
                        ->capture_default_str();
                    app->add_option("--mask-ratio", o->mask_ratio,
                                    "croco, 3d+croco: share of view 1's patches masked")
                        ->capture_default_str();
                    app->add_option("--croco-weight", o->croco_weight,
                                    "3d+croco: weight of the completion loss beside the 3D loss (> 0)")
                        ->capture_default_str();
                    return [o, size, enc, dec, size_option]() -> int {
                      o->size_given = size_option->count() > 0;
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
                      if (o->resume && (o->out.empty() || !o->init.empty())) {
                        std::cerr << "pretrain: --resume continues the run at --out (and takes no --init)\n";
                        return kExitUsage;
                      }
                      auto order = ParsePairOrder(o->order_name);
                      if (!order.ok()) {
                        std::cerr << "pretrain: --order: " << order.status().message() << "\n";
                        return kExitUsage;
                      }
                      o->order = *order;
                      if (auto st = o->gaps.Check(); !st.ok()) {
                        std::cerr << "pretrain: " << st.message() << "\n";
                        return kExitUsage;
                      }
                      if (o->batch < 1 || o->eval_every < 1 || o->log_every < 1 || o->save_every < 0 ||
                          o->eval_pairs < 1 || o->warmup < 1 || !(o->conf_alpha > 0)) {
                        std::cerr << "pretrain: --batch, --eval-every, --eval-pairs, --log-every and --warmup must "
                                     "be >= 1, --save-every >= 0, --conf-alpha > 0\n";
                        return kExitUsage;
                      }
                      if (!o->regression() && !o->completion()) {
                        std::cerr << "pretrain: --objective must be 3d, croco or 3d+croco, got '" << o->objective
                                  << "'\n";
                        return kExitUsage;
                      }
                      if (!(o->croco_weight > 0) || !std::isfinite(o->croco_weight)) {
                        std::cerr << "pretrain: --croco-weight must be > 0, got " << o->croco_weight << "\n";
                        return kExitUsage;
                      }
                      if (!o->init_head.empty() && (!o->completion() || o->resume)) {
                        std::cerr << "pretrain: --init-head starts a new croco or 3d+croco run (its completion "
                                     "head; --resume reloads the run's own)\n";
                        return kExitUsage;
                      }
                      if (!(o->mask_ratio >= 0 && o->mask_ratio < 1)) {
                        std::cerr << "pretrain: --mask-ratio must be in [0, 1)\n";
                        return kExitUsage;
                      }
                      for (int g : o->eval_gaps)
                        if (g < 1) {
                          std::cerr << "pretrain: --eval-gaps must be >= 1\n";
                          return kExitUsage;
                        }
                      return RunPretrain(*o);
                    };
                  });

}  // namespace
}  // namespace fleetcal::tools
