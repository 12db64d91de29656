// The calibrate job (paper Sec. 3, Fig. 2): sample calibration frames, predict
// all pairs, robust global alignment with confidence re-weighting, pseudo-labels
// from the calibrated confidence, LoRA fine-tuning on the pooled labels of the
// job's scenes (one scene, or a group: App. A.8), the adapter as the artifact.
#include <chrono>
#include <algorithm>
#include <cmath>

#include <spdlog/spdlog.h>

#include "common/fs.h"
#include "common/safetensors.h"
#include "jobs/eval/metrics.h"
#include "jobs/handlers/handlers.h"
#include "jobs/handlers/label_quality.h"
#include "jobs/handlers/pipeline.h"
#include "jobs/model/lora.h"
#include "jobs/train/finetune.h"

namespace fleetcal::jobs {

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

torch::Tensor ToTensor(const std::vector<float>& v, std::vector<int64_t> shape) {
  return torch::from_blob(const_cast<float*>(v.data()), shape, torch::kFloat).clone();
}
torch::Tensor ToMask(const std::vector<uint8_t>& v, std::vector<int64_t> shape) {
  return torch::from_blob(const_cast<uint8_t*>(v.data()), shape, torch::kUInt8).clone().to(torch::kBool);
}

// Per-scene numbers that go to diagnostics.json and the metrics table.
struct SceneDiag {
  std::string scene;
  std::vector<int> frames;
  int pairs = 0;
  double align_loss = 0;
  int align_iterations = 0;     // the solver's outer iterations
  double pseudo_coverage = 0;   // fraction of predicted pixels kept
  // The same per view of a pair: view 1 is the pair's reference image (its
  // own depth), view 2 the other image in view 1's frame (the pair's motion).
  double pseudo_coverage_view1 = 0, pseudo_coverage_view2 = 0;
  double pseudo_cutoff_view2 = 0;  // pseudo_cutoff is view 1's
  double conf_mean_raw = 0;     // transformed raw confidence, mean
  double weight_mean = 0;       // calibrated weight, mean
  double pseudo_cutoff = 0;     // the score cutoff used
  // With ground-truth poses: the ATE (m) of the calibration frames' aligned
  // trajectory, i.e. how good the geometry behind the pseudo-labels is. NaN
  // without poses.
  double align_ate_m = std::nan("");
  double align_ate_collapsed_m = std::nan("");  // the same cameras all at one point
  double seconds_load = 0, seconds_predict = 0, seconds_align = 0;
  // With ground truth: the labels' and the predictions' point error (Eq. 11-12)
  // per view, on the selected pixels and on every pixel (label_quality.h).
  bool has_label_quality = false;
  LabelQuality label_quality{};
};

// A scene must keep at least this fraction of the pixels it predicted as
// labels. Fine-tuning on none returns the base model unchanged (LoRA's B
// starts at zero and no gradient moves it), so a job that went on would store
// an "adapter" that calibrates nothing and report it as a calibration; a handful
// of pixels fits noise. One in a thousand is far below what a working
// selection keeps (view 2 alone, the sparse side, keeps 0.3 % and more).
constexpr double kMinLabelFraction = 1e-3;

// The scene's labels after every narrowing, counted against the floor: an
// InvalidArgument (permanent: the same config and segment select the same
// pixels) naming the scene, the pixels considered and kept, the cutoffs, and
// the config fields that set them.
Status CheckEnoughLabels(const std::string& scene, const std::vector<std::vector<uint8_t>>& masks_i,
                         const std::vector<std::vector<uint8_t>>& masks_j, const align::PseudoLabelSummary& selection,
                         const RunConfig& cfg) {
  int64_t considered = 0, kept = 0;
  for (const auto* masks : {&masks_i, &masks_j})
    for (const auto& m : *masks) {
      considered += static_cast<int64_t>(m.size());
      kept += std::count(m.begin(), m.end(), uint8_t{1});
    }
  const auto needed = static_cast<int64_t>(std::ceil(kMinLabelFraction * static_cast<double>(considered)));
  if (kept >= std::max<int64_t>(1, needed)) return Status::Ok();
  auto number = [](double x) { return nlohmann::json(x).dump(); };  // shortest form that reads back
  const std::string threshold =
      cfg.pseudo.keep_fraction > 0
          ? "pseudo.keep_fraction " + number(cfg.pseudo.keep_fraction) + " (keep_by " + cfg.pseudo.keep_by + ")"
          : "pseudo.cutoff " + number(cfg.pseudo.cutoff);
  return InvalidArgument("scene " + scene + ": pseudo-label selection kept " + std::to_string(kept) + " of " +
                         std::to_string(considered) + " pixels considered, fewer than the " +
                         std::to_string(std::max<int64_t>(1, needed)) + " a scene needs to train on; threshold " +
                         threshold + " (pseudo.select " + cfg.pseudo.select + ", pseudo.source " +
                         cfg.pseudo.source + "), score cutoffs view 1 " + number(selection.cutoff_view1) +
                         ", view 2 " + number(selection.cutoff_view2));
}

// One scene of the job through sampling, prediction and alignment: what
// its pseudo-labels are made from.
struct AlignedScene {
  ViewSet views;
  align::AlignProblem problem;
  align::AlignResult aligned;
  align::ConfTransform transform;  // the aligner's confidence scale
};

// The calibration frames of the scene (sampled from its calibration split)
// at the model's size.
StatusOr<ViewSet> LoadCalibrationViews(const SegmentRef& ref, const RunConfig& cfg, int size, int patch_size,
                                       SceneDiag* d) {
  auto t0 = Clock::now();
  auto seg = data::ReadSegment(ref.path);
  if (!seg.ok()) return seg.status().WithContext("scene " + ref.scene);
  const data::Split split = SplitOfConfig(seg->frames.size(), cfg);
  if (static_cast<int>(split.calibration.size()) < 2)
    return InvalidArgument("scene " + ref.scene + ": segment " + ref.path + " has " +
                           std::to_string(seg->frames.size()) + " frames, too few for a calibration split");
  d->frames = cfg.calib_sampling == "even" ? data::EvenFrames(split.calibration, cfg.calib_images)
                                           : data::SampleFrames(split.calibration, cfg.calib_images, cfg.sample_seed);
  ASSIGN_OR_RETURN(ViewSet views, LoadViews(*seg, d->frames, size, patch_size));
  d->seconds_load = Seconds(t0);
  return views;
}

// With the segment's poses: the ATE of the aligned calibration trajectory,
// and that of all cameras collapsed to one point (the ceiling).
void MeasureAlignmentAte(const ViewSet& views, const align::AlignResult& aligned, SceneDiag* d) {
  if (views.gt_world_from_cam.size() != aligned.views.size()) return;
  std::vector<Eigen::Matrix4d> est;
  for (const auto& v : aligned.views) est.push_back(v.world_from_cam);
  if (auto ate = eval::ComputeAteFromPoses(est, views.gt_world_from_cam); ate.ok()) d->align_ate_m = ate->rmse;
  std::vector<Eigen::Vector3d> centres;
  for (const auto& T : views.gt_world_from_cam) centres.push_back(T.topRightCorner<3, 1>());
  d->align_ate_collapsed_m = eval::CollapsedAte(centres);
}

// Predicts the scene's pairs and aligns them globally; Eq. 10's selection is
// the aligner's (MakeAlignOptions passes the run config's pseudo options).
StatusOr<AlignedScene> PredictAndAlign(const SegmentRef& ref, ViewSet views, const RunConfig& cfg, BaseModel& base,
                                       const std::string& device, const std::string& stage_suffix, JobContext& ctx,
                                       const std::string& job, SceneDiag* d) {
  auto t1 = Clock::now();
  ASSIGN_OR_RETURN(auto edges, PairGraph(static_cast<int>(views.images.size()), cfg.pair_graph));
  d->pairs = static_cast<int>(edges.size());
  ASSIGN_OR_RETURN(align::AlignProblem problem,
                   PredictPairs(*base.net, views, edges, device, &ctx, "predict" + stage_suffix));
  d->seconds_predict = Seconds(t1);
  if (ctx.cancelled()) return Cancelled("job " + job + " cancelled");

  auto t2 = Clock::now();
  ctx.Progress("align" + stage_suffix, 0);
  ASSIGN_OR_RETURN(align::AlignOptions align_options, AlignOptionsForViews(cfg, views, ref));
  auto aligned = align::GlobalAlign(problem, align_options);
  if (!aligned.ok()) return aligned.status().WithContext("scene " + ref.scene + ": global alignment");
  d->seconds_align = Seconds(t2);
  d->align_loss = aligned->final_loss;
  d->align_iterations = aligned->iterations;
  MeasureAlignmentAte(views, *aligned, d);
  ctx.Progress("align" + stage_suffix, 1);
  return AlignedScene{std::move(views), std::move(problem), std::move(*aligned), align_options.conf_transform};
}

// The training pairs of an aligned scene: the aligner's labels at its
// selection, or (pseudo.source ground_truth) the true geometry at the selected
// pixels, or (ground_truth_all, the paper's DUSt3R-GT-FT upper bound) at every
// pixel that has ground truth. Fills the scene's label figures; fails when
// the selection keeps too few labels to train on (CheckEnoughLabels).
Status MakeSceneSamples(const SegmentRef& ref, AlignedScene& scene, const RunConfig& cfg,
                        std::vector<train::PairSample>* samples, SceneDiag* d) {
  const ViewSet& views = scene.views;
  const align::AlignProblem& problem = scene.problem;
  const int64_t h = views.height, w = views.width, hw = h * w;
  const bool gt_labels = cfg.pseudo.source != "alignment";
  const bool gt_everywhere = cfg.pseudo.source == "ground_truth_all";
  const bool has_gt = views.gt_depth.size() == views.images.size() &&
                      views.gt_world_from_cam.size() == views.images.size() &&
                      views.gt_focal.size() == views.images.size();
  if (gt_labels && !has_gt)
    return InvalidArgument("scene " + ref.scene + ": pseudo.source \"" + cfg.pseudo.source +
                           "\" needs the segment's depth, poses and intrinsics; " + ref.path + " lacks some");
  double conf_sum = 0, weight_sum = 0;
  // The method's selection per edge, kept for the label-quality figures
  // before the upper bounds replace it.
  std::vector<std::vector<uint8_t>> selected_i, selected_j;
  // ground_truth: each view's own true points, made once for all its pairs.
  std::vector<std::vector<float>> own_pts(gt_labels ? views.images.size() : 0);
  std::vector<std::vector<uint8_t>> own_valid(own_pts.size());
  std::vector<std::vector<uint8_t>> masks_i, masks_j;
  std::vector<train::PairSample> scene_samples;
  for (size_t e = 0; e < problem.edges.size(); ++e) {
    const auto& pred = problem.edges[e];
    auto& pair = scene.aligned.pairs[e];
    for (int64_t p = 0; p < hw; ++p) {
      conf_sum += static_cast<double>(align::ScaleConfidence(pred.conf_i[p], scene.transform)) +
                  align::ScaleConfidence(pred.conf_j[p], scene.transform);
      weight_sum += pair.weight_i[p] + pair.weight_j[p];
    }
    if (has_gt) selected_i.push_back(pair.valid_i), selected_j.push_back(pair.valid_j);
    if (gt_everywhere) {
      std::fill(pair.valid_i.begin(), pair.valid_i.end(), 1);
      std::fill(pair.valid_j.begin(), pair.valid_j.end(), 1);
    }
    train::PairSample s;
    s.img1 = views.images[pred.i];
    s.img2 = views.images[pred.j];
    if (gt_labels) {
      if (own_pts[pred.i].empty()) GtPointsInCam(views, pred.i, pred.i, &own_pts[pred.i], &own_valid[pred.i]);
      const std::vector<float>& gi = own_pts[pred.i];
      const std::vector<uint8_t>& vi = own_valid[pred.i];
      std::vector<float> gj;
      std::vector<uint8_t> vj;
      GtPointsInCam(views, pred.i, pred.j, &gj, &vj);
      for (int64_t p = 0; p < hw; ++p) {
        pair.valid_i[p] = pair.valid_i[p] && vi[p];
        pair.valid_j[p] = pair.valid_j[p] && vj[p];
      }
      s.pts1 = ToTensor(gi, {h, w, 3});
      s.pts2 = ToTensor(gj, {h, w, 3});
    } else {
      s.pts1 = ToTensor(pair.label_i, {h, w, 3});
      s.pts2 = ToTensor(pair.label_j, {h, w, 3});
    }
    s.mask1 = ToMask(pair.valid_i, {h, w});
    s.mask2 = ToMask(pair.valid_j, {h, w});
    masks_i.push_back(pair.valid_i);
    masks_j.push_back(pair.valid_j);
    scene_samples.push_back(std::move(s));
  }
  if (has_gt) {
    d->has_label_quality = true;
    d->label_quality = MeasureLabelQuality(views, problem, scene.aligned, selected_i, selected_j);
  }
  RETURN_IF_ERROR(CheckEnoughLabels(ref.scene, masks_i, masks_j, scene.aligned.pseudo_labels, cfg));
  const align::PseudoLabelCoverage coverage = align::CoverageOf(masks_i, masks_j);
  const double total = 2.0 * hw * problem.edges.size();
  d->pseudo_cutoff = scene.aligned.pseudo_labels.cutoff_view1;
  d->pseudo_cutoff_view2 = scene.aligned.pseudo_labels.cutoff_view2;
  d->pseudo_coverage = coverage.all;
  d->pseudo_coverage_view1 = coverage.view1;
  d->pseudo_coverage_view2 = coverage.view2;
  d->conf_mean_raw = total > 0 ? conf_sum / total : 0;
  d->weight_mean = total > 0 ? weight_sum / total : 0;
  for (auto& s : scene_samples) samples->push_back(std::move(s));
  return Status::Ok();
}

// What fine-tuning produced: the LoRA layers wrapped, the losses and its time.
struct FineTuned {
  int lora_layers = 0;
  train::FinetuneResult trained;
  double seconds = 0;
};

// LoRA fine-tuning of the base model on the pooled pseudo-labels (App. A.3).
StatusOr<FineTuned> FineTuneLora(BaseModel& base, const std::vector<train::PairSample>& samples,
                                 const RunConfig& cfg, const std::string& device, JobContext& ctx) {
  auto t3 = Clock::now();
  ctx.Progress("train", 0);
  model::LoraOptions lo;
  lo.rank = cfg.lora.rank;
  lo.alpha = cfg.lora.alpha;
  lo.seed = static_cast<uint64_t>(cfg.train.seed);
  auto wrapped = model::ApplyLora(*base.net, lo);
  if (!wrapped.ok()) return wrapped.status().WithContext("LoRA");
  train::FinetuneOptions fo;
  fo.epochs = cfg.train.epochs;
  fo.batch_size = cfg.train.batch;
  fo.lr = cfg.train.lr;
  fo.lr_min = cfg.train.lr_min;
  fo.weight_decay = cfg.train.weight_decay;
  fo.loss.alpha = cfg.train.loss_alpha > 0 ? cfg.train.loss_alpha : base.conf_alpha;
  fo.seed = static_cast<uint64_t>(cfg.train.seed);
  fo.trainable = train::Trainable::kLora;
  fo.device = device;
  base.net->train();
  auto trained = train::Finetune(
      *base.net, samples, fo, [&](const std::string&, double f) { ctx.Progress("train", f); },
      [&] { return ctx.cancelled(); });
  base.net->eval();
  if (!trained.ok()) return trained.status().WithContext("fine-tuning");
  return FineTuned{*wrapped, std::move(*trained), Seconds(t3)};
}

// The adapter's safetensors bytes with its lineage: base weights, scenes,
// and (re-emitted into the metadata) the run config's hash and the job.
StatusOr<std::string> AdapterBytes(const BaseModel& base, const std::vector<std::string>& scenes,
                                   const RunConfig& cfg, const std::string& job) {
  model::AdapterInfo info;
  info.base_sha256 = base.sha256;
  info.scenes = scenes;
  info.fp16 = cfg.lora.dtype == "f16";
  ASSIGN_OR_RETURN(std::string adapter_bytes, model::SerializeAdapter(*base.net, info));
  ASSIGN_OR_RETURN(auto file, SafetensorsFile::FromBytes(adapter_bytes, "adapter"));
  SafetensorsWriter w;
  for (const auto& [k, v] : file->metadata()) w.SetMetadata(k, v);
  w.SetMetadata("run_config_sha256", cfg.Hash());
  w.SetMetadata("job", job);
  for (const auto& name : file->names()) {
    ASSIGN_OR_RETURN(TensorView t, file->Get(name));
    w.Add(name, t.dtype, t.shape, t.data, t.bytes);
  }
  return w.Serialize();
}

// One scene's entry of diagnostics.json.
nlohmann::json SceneDiagJson(const SceneDiag& d) {
  nlohmann::json j = {{"scene", d.scene}, {"frames", d.frames}, {"pairs", d.pairs},
                      {"align_loss", d.align_loss}, {"align_iterations", d.align_iterations},
                      {"pseudo_coverage", d.pseudo_coverage},
                      {"pseudo_coverage_view1", d.pseudo_coverage_view1},
                      {"pseudo_coverage_view2", d.pseudo_coverage_view2},
                      {"conf_mean_before", d.conf_mean_raw}, {"weight_mean_after", d.weight_mean},
                      {"seconds_load", d.seconds_load}, {"seconds_predict", d.seconds_predict},
                      {"seconds_align", d.seconds_align}};
  if (std::isfinite(d.align_ate_m)) {
    j["align_ate_m"] = d.align_ate_m;
    j["align_ate_collapsed_m"] = d.align_ate_collapsed_m;
  }
  return j;
}

// One scene's rows of the metrics table (stage "calibration").
void AddSceneMetrics(const SceneDiag& d, const FineTuned& tuned, std::vector<JobMetric>* metrics) {
  auto add = [&](const std::string& name, double value) { metrics->push_back({d.scene, "calibration", name, value}); };
  if (std::isfinite(d.align_ate_m)) {
    add("align_ate_m", d.align_ate_m);
    add("align_ate_collapsed_m", d.align_ate_collapsed_m);
  }
  for (const auto& [name, value] :
       std::vector<std::pair<std::string, double>>{{"pseudo_coverage", d.pseudo_coverage},
                                                   {"pseudo_coverage_view1", d.pseudo_coverage_view1},
                                                   {"pseudo_coverage_view2", d.pseudo_coverage_view2},
                                                   {"align_loss", d.align_loss},
                                                   {"conf_mean_before", d.conf_mean_raw},
                                                   {"weight_mean_after", d.weight_mean},
                                                   {"pseudo_cutoff", d.pseudo_cutoff},
                                                   {"pseudo_cutoff_view2", d.pseudo_cutoff_view2},
                                                   {"seconds_predict", d.seconds_predict},
                                                   {"seconds_align", d.seconds_align}})
    add(name, value);
  if (d.has_label_quality)
    for (int view = 0; view < 2; ++view)
      for (int mask = 0; mask < 2; ++mask) {
        const std::string suffix = "_view" + std::to_string(view + 1) + (mask ? "_selected" : "_all");
        const double label = d.label_quality.label_error[view][mask];
        const double pred = d.label_quality.prediction_error[view][mask];
        if (std::isfinite(label)) add("label_err" + suffix, label);
        if (std::isfinite(pred)) add("pred_err" + suffix, pred);
      }
  add("seconds_train", tuned.seconds);
  if (!tuned.trained.epoch_loss.empty()) add("train_loss_last", tuned.trained.epoch_loss.back());
}

}  // namespace

StatusOr<JobResult> RunCalibrate(const JobSpec& spec, JobContext& ctx) {
  ASSIGN_OR_RETURN(RunConfig cfg, ConfigOfSpec(spec));
  ASSIGN_OR_RETURN(std::vector<SegmentRef> segments, SegmentsOfSpec(spec));
  const std::string device = ResolveDevice(cfg.device);
  SetTorchThreads(cfg.threads);
  auto job_start = Clock::now();
  ctx.Progress("load", 0);
  ASSIGN_OR_RETURN(BaseModel base, LoadBaseModel(cfg, device));
  const auto& mc = base.net->config();
  const int size = ModelImageSize(cfg, mc);
  ctx.Log("calibrate: base model " + base.weights_path + " (sha256 " + base.sha256.substr(0, 12) + "), device " +
          device + ", image size " + std::to_string(size) + ", " + std::to_string(segments.size()) + " scene(s)");

  std::vector<train::PairSample> samples;
  std::vector<SceneDiag> diags;
  std::vector<std::string> scenes;
  for (size_t k = 0; k < segments.size(); ++k) {
    const SegmentRef& ref = segments[k];
    SceneDiag d;
    d.scene = ref.scene;
    scenes.push_back(ref.scene);
    const std::string stage_suffix =
        segments.size() > 1 ? " " + std::to_string(k + 1) + "/" + std::to_string(segments.size()) : "";
    ASSIGN_OR_RETURN(ViewSet views, LoadCalibrationViews(ref, cfg, size, mc.patch_size, &d));
    ASSIGN_OR_RETURN(AlignedScene scene,
                     PredictAndAlign(ref, std::move(views), cfg, base, device, stage_suffix, ctx, spec.job, &d));
    RETURN_IF_ERROR(MakeSceneSamples(ref, scene, cfg, &samples, &d));
    ctx.Log("calibrate: scene " + ref.scene + ": " + std::to_string(d.pairs) + " pairs, align loss " +
            std::to_string(d.align_loss) + ", pseudo-label coverage " + std::to_string(d.pseudo_coverage));
    diags.push_back(d);
  }

  ASSIGN_OR_RETURN(FineTuned tuned, FineTuneLora(base, samples, cfg, device, ctx));
  ASSIGN_OR_RETURN(std::string adapter_bytes, AdapterBytes(base, scenes, cfg, spec.job));
  const std::string adapter_path = ctx.scratch_dir() + "/adapter.safetensors";
  RETURN_IF_ERROR(WriteFileAtomic(adapter_path, adapter_bytes));

  JobResult result;
  nlohmann::json diag = {{"job", spec.job},
                         {"base_model", base.weights_path},
                         {"base_model_sha256", base.sha256},
                         {"run_config_sha256", cfg.Hash()},
                         {"run_config", cfg.ToJson()},
                         {"device", device},
                         {"lora_layers", tuned.lora_layers},
                         {"adapter_bytes", adapter_bytes.size()},
                         {"train_epoch_loss", tuned.trained.epoch_loss},
                         {"train_first_loss", tuned.trained.first_loss},
                         {"train_steps", tuned.trained.steps},
                         {"seconds_train", tuned.seconds},
                         {"seconds_total", Seconds(job_start)}};
  diag["scenes"] = nlohmann::json::array();
  for (const auto& d : diags) {
    diag["scenes"].push_back(SceneDiagJson(d));
    AddSceneMetrics(d, tuned, &result.metrics);
  }
  JobArtifact adapter;
  adapter.kind = "adapter";
  adapter.name = "adapter.safetensors";
  adapter.path = adapter_path;
  adapter.scenes = scenes;
  result.artifacts.push_back(adapter);
  JobArtifact diagnostics;
  diagnostics.kind = "diagnostics";
  diagnostics.name = "calibrate_diagnostics.json";
  diagnostics.bytes = diag.dump(2);
  result.artifacts.push_back(diagnostics);
  ctx.Progress("done", 1);
  ctx.Log("calibrate: adapter " + std::to_string(adapter_bytes.size()) + " bytes, train loss " +
          std::to_string(tuned.trained.first_loss) + " -> " +
          (tuned.trained.epoch_loss.empty() ? std::string("n/a") : std::to_string(tuned.trained.epoch_loss.back())) +
          ", " + std::to_string(Seconds(job_start)) + " s");
  return result;
}

void RegisterJobHandlers(HandlerRegistry& registry) {
  registry.Register("calibrate", RunCalibrate);
  registry.Register("evaluate", RunEvaluate);
}

}  // namespace fleetcal::jobs
