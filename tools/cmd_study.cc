// `fleetcal study`: the held-out science check of LoRA3D self-calibration.
// Synthesizes N segments of a shifted domain (a seed distinct from the
// pretraining and held-out lists), and for each one runs the product handlers
// in-process, exactly as a worker would: calibrate (pseudo-labels selected by
// the calibrated confidence, the paper's method) and evaluate (pretrained vs
// self-calibrated); with --ablation also calibrate with pseudo-labels selected
// by the raw confidence (paper Fig. 7a-b) and evaluate that adapter under the
// same evaluation config, so the pretrained side is computed once and cached;
// with --upper-bound also fine-tune on the segment's ground truth, every pixel
// that has it (the paper's DUSt3R-GT-FT).
//
// Each segment's numbers go to OUT/results/<scene>.json as soon as they exist:
// a rerun skips finished segments (same config), and `--shard K/N` splits the
// segments over processes that share OUT. The summary (per-segment table, the
// share of segments with a lower ATE, median ATE and AFE change) is printed at
// the end, or alone with --summary-only.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <map>
#include <thread>

#include <sstream>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "common/fs.h"
#include "common/segment_list.h"
#include "jobs/data/synth.h"
#include "jobs/eval/metrics.h"
#include "jobs/handlers/handlers.h"
#include "jobs/run_config.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

struct StudyOptions {
  std::string out = "fleetcal-study";
  int segments = 20;
  std::string domain = "dusk";
  // Pretraining used seed 100 (day) and the held-out lists seed 200: 300 gives
  // streets neither has seen.
  uint64_t seed = 300;
  int frames = 200;
  std::string size = "256x192";
  std::string config;  // run config JSON; empty = the run config defaults
  std::string model;   // base weights; empty = the run config's (the shipped model)
  bool ablation = false;
  bool upper_bound = false;  // also fine-tune on ground-truth labels (DUSt3R-GT-FT)
  // Only the ablation, only on segments whose main result exists (a process
  // beside the shards that fills in the ablation behind them).
  bool ablation_only = false;
  int threads = 0;     // torch threads per process; 0 = all cores
  int shard = 0, num_shards = 1;
  bool summary_only = false;
  bool prepare_only = false;  // synthesize the segments and stop (before shards start)
  std::string json_out;  // also write the summary here
};

// A JobContext for in-process handler calls: logs to stderr with the scene.
class StudyContext : public JobContext {
 public:
  StudyContext(std::string scene, std::string dir) : scene_(std::move(scene)), dir_(std::move(dir)) {}
  void Progress(const std::string&, double) override {}
  void Log(const std::string& line) override { std::cerr << "study: " << scene_ << ": " << line << "\n"; }
  bool cancelled() const override { return false; }
  const std::string& scratch_dir() const override { return dir_; }

 private:
  std::string scene_, dir_;
};

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

// metrics of a JobResult as {"variant/name": value}.
json MetricsOf(const JobResult& r) {
  json m = json::object();
  for (const auto& x : r.metrics) m[x.variant + "/" + x.name] = x.value;
  return m;
}

// One calibrate + evaluate of a segment. `calib_config` selects the
// pseudo-labels; `eval_config` is the evaluation's (shared by every variant).
StatusOr<json> CalibrateAndEvaluate(const SegmentEntry& seg, const json& calib_config, const json& eval_config,
                                    const std::string& work_dir, const std::string& variant) {
  json segs = json::array({{{"scene", seg.scene}, {"path", seg.path}}});
  const std::string dir = work_dir + "/" + variant;
  RETURN_IF_ERROR(MakeDirs(dir + "/calibrate"));
  RETURN_IF_ERROR(MakeDirs(dir + "/evaluate"));
  JobSpec cal;
  cal.job = "study-" + seg.scene + "-" + variant + "-calibrate";
  cal.attempt = 1;
  cal.kind = "calibrate";
  cal.scenes = {seg.scene};
  cal.spec = {{"segments", segs}, {"config", calib_config}};
  StudyContext cal_ctx(seg.scene, dir + "/calibrate");
  auto t0 = Clock::now();
  auto calibrated = jobs::RunCalibrate(cal, cal_ctx);
  if (!calibrated.ok()) return calibrated.status().WithContext("calibrate " + seg.scene + " (" + variant + ")");
  const double seconds_calibrate = Seconds(t0);
  std::string adapter;
  for (const auto& a : calibrated->artifacts)
    if (a.kind == "adapter") adapter = a.path;
  if (adapter.empty()) return Internal("calibrate " + seg.scene + " returned no adapter file");

  JobSpec ev;
  ev.job = "study-" + seg.scene + "-" + variant + "-evaluate";
  ev.attempt = 1;
  ev.kind = "evaluate";
  ev.scenes = {seg.scene};
  ev.spec = {{"segments", segs},
             {"config", eval_config},
             {"calibrate_job", cal.job},
             {"inputs", {{"adapter", {{"path", adapter}}}}}};
  StudyContext ev_ctx(seg.scene, dir + "/evaluate");
  auto t1 = Clock::now();
  auto evaluated = jobs::RunEvaluate(ev, ev_ctx);
  if (!evaluated.ok()) return evaluated.status().WithContext("evaluate " + seg.scene + " (" + variant + ")");
  // The small artifacts (trajectories, diagnostics) beside the PLY, to look at.
  for (const auto* r : {&*calibrated, &*evaluated})
    for (const auto& a : r->artifacts)
      if (!a.bytes.empty()) RETURN_IF_ERROR(WriteFileAtomic(dir + "/" + a.name, a.bytes));
  json out = {{"calibrate", MetricsOf(*calibrated)},
              {"evaluate", MetricsOf(*evaluated)},
              {"seconds_calibrate", seconds_calibrate},
              {"seconds_evaluate", Seconds(t1)}};
  return out;
}

double Get(const json& j, const std::string& a, const std::string& b) {
  if (!j.contains(a) || !j[a].contains(b) || !j[a][b].is_number()) return NAN;
  return j[a][b].get<double>();
}

// The ATE of a trajectory collapsed to one point, from a TUM file of the
// ground truth (eval::CollapsedAte).
double CollapsedAte(const std::string& tum_file) {
  auto text = ReadFile(tum_file);
  if (!text.ok()) return NAN;
  std::vector<Eigen::Vector3d> c;
  std::istringstream in(*text);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream l(line);
    double t = 0;
    Eigen::Vector3d p;
    if (l >> t >> p.x() >> p.y() >> p.z()) c.push_back(p);
  }
  return eval::CollapsedAte(c);
}

// The per-segment table and the aggregate figures of every finished segment.
json Summarize(const std::vector<SegmentEntry>& segments, const std::string& results_dir,
               const std::string& work_dir, bool print) {
  struct Column {
    std::string key, label;
  };
  std::vector<Column> variants = {{"calibrated", "calibrated conf."},
                                  {"raw", "raw conf. (ablation)"},
                                  {"gt", "GT labels (upper bound)"}};
  json summary = {{"segments", json::array()}};
  std::map<std::string, std::vector<double>> ate_change, afe_change, pe_change;
  std::map<std::string, int> improved, counted;
  std::vector<double> ate_pre_all, afe_pre_all, ate_collapsed_all;
  // The ATE split along and across the travel, and the step-length error
  // (eval::AteResult), per model: "pretrained" and each variant's key.
  std::map<std::string, std::vector<double>> along_all, cross_all, step_all;
  // Label over prediction error (label_quality.h): view 1 and view 2 on the
  // selected pixels, view 2 on all its pixels.
  const char* lq_keys[3] = {"view1_selected", "view2_selected", "view2_all"};
  std::vector<double> lq_all[3];
  if (print)
    std::printf("\n%-14s %8s %8s %8s %8s %8s | %7s %7s %7s | %6s %6s %6s | %5s %6s | %5s %5s %5s\n", "scene",
                "ATE pre", "ATE cal", "ATE raw", "ATE gt", "ATE 1pt", "AFE pre", "AFE cal", "AFE raw", "PE pre",
                "PE cal", "PE raw", "cover", "GA/1pt", "LP1s", "LP2s", "LP2");
  for (const auto& seg : segments) {
    auto text = ReadFile(results_dir + "/" + seg.scene + ".json");
    if (!text.ok()) continue;
    json r = json::parse(*text, nullptr, false);
    if (!r.is_object()) continue;
    double ate_pre = NAN, afe_pre = NAN, pe_pre = NAN, cover = NAN, calib_ga = NAN;
    double lq[3] = {NAN, NAN, NAN};
    std::array<double, 3> split_pre = {NAN, NAN, NAN};  // along, cross, step of the pretrained model
    std::map<std::string, double> ate, afe, pe;
    for (const auto& v : variants) {
      if (!r.contains(v.key)) continue;
      const json& e = r[v.key]["evaluate"];
      auto metric = [&](const std::string& name) {
        return e.contains(name) && e[name].is_number() ? e[name].get<double>() : NAN;
      };
      ate_pre = metric("pretrained/ate_m");
      afe_pre = metric("pretrained/afe_pct");
      pe_pre = metric("pretrained/point_err");
      ate[v.key] = metric("calibrated/ate_m");
      split_pre = {metric("pretrained/ate_along_m"), metric("pretrained/ate_cross_m"), metric("pretrained/step_err")};
      along_all[v.key].push_back(metric("calibrated/ate_along_m"));
      cross_all[v.key].push_back(metric("calibrated/ate_cross_m"));
      step_all[v.key].push_back(metric("calibrated/step_err"));
      afe[v.key] = metric("calibrated/afe_pct");
      pe[v.key] = metric("calibrated/point_err");
      if (v.key == "calibrated") {
        cover = Get(r[v.key], "calibrate", "calibration/pseudo_coverage");
        calib_ga = Get(r[v.key], "calibrate", "calibration/align_ate_m") /
                   Get(r[v.key], "calibrate", "calibration/align_ate_collapsed_m");
        for (int k = 0; k < 3; ++k) {
          lq[k] = Get(r[v.key], "calibrate", std::string("calibration/label_err_") + lq_keys[k]) /
                  Get(r[v.key], "calibrate", std::string("calibration/pred_err_") + lq_keys[k]);
          if (std::isfinite(lq[k])) lq_all[k].push_back(lq[k]);
        }
      }
      if (std::isfinite(ate_pre) && std::isfinite(ate[v.key])) {
        ++counted[v.key];
        improved[v.key] += ate[v.key] < ate_pre;
        ate_change[v.key].push_back(100.0 * (ate[v.key] - ate_pre) / ate_pre);
      }
      if (std::isfinite(afe_pre) && std::isfinite(afe[v.key])) afe_change[v.key].push_back(afe[v.key] - afe_pre);
      if (std::isfinite(pe_pre) && std::isfinite(pe[v.key])) pe_change[v.key].push_back(100.0 * (pe[v.key] - pe_pre) / pe_pre);
    }
    ate_pre_all.push_back(ate_pre);
    along_all["pretrained"].push_back(split_pre[0]);
    cross_all["pretrained"].push_back(split_pre[1]);
    step_all["pretrained"].push_back(split_pre[2]);
    afe_pre_all.push_back(afe_pre);
    auto val = [](const std::map<std::string, double>& m, const std::string& k) {
      auto it = m.find(k);
      return it == m.end() ? NAN : it->second;
    };
    const double collapsed = CollapsedAte(work_dir + "/" + seg.scene + "/calibrated/trajectory_gt.txt");
    r["ate_collapsed_m"] = collapsed;
    ate_collapsed_all.push_back(collapsed);
    if (print)
      std::printf("%-14s %8.2f %8.2f %8.2f %8.2f %8.2f | %7.2f %7.2f %7.2f | %6.3f %6.3f %6.3f | %5.2f %6.2f | "
                  "%5.2f %5.2f %5.2f\n",
                  seg.scene.c_str(), ate_pre, val(ate, "calibrated"), val(ate, "raw"), val(ate, "gt"), collapsed, afe_pre,
                  val(afe, "calibrated"), val(afe, "raw"), pe_pre, val(pe, "calibrated"), val(pe, "raw"), cover,
                  calib_ga, lq[0], lq[1], lq[2]);
    summary["segments"].push_back(r);
  }
  json agg = json::object();
  for (const auto& v : variants) {
    if (!counted[v.key]) continue;
    agg[v.key] = {{"segments", counted[v.key]},
                  {"ate_lower", improved[v.key]},
                  {"ate_lower_share", double(improved[v.key]) / counted[v.key]},
                  {"median_ate_change_pct", eval::MedianOfFinite(ate_change[v.key])},
                  {"median_afe_change_pts", eval::MedianOfFinite(afe_change[v.key])},
                  {"median_point_err_change_pct", eval::MedianOfFinite(pe_change[v.key])}};
    if (print)
      std::printf("%-22s ATE lower on %d of %d segments (%.0f %%), median ATE change %+.1f %%, median AFE change "
                  "%+.2f points, median point error change %+.1f %%\n",
                  v.label.c_str(), improved[v.key], counted[v.key], 100.0 * improved[v.key] / counted[v.key],
                  eval::MedianOfFinite(ate_change[v.key]), eval::MedianOfFinite(afe_change[v.key]), eval::MedianOfFinite(pe_change[v.key]));
  }
  agg["median_ate_pretrained_m"] = eval::MedianOfFinite(ate_pre_all);
  agg["median_afe_pretrained_pct"] = eval::MedianOfFinite(afe_pre_all);
  agg["median_ate_collapsed_m"] = eval::MedianOfFinite(ate_collapsed_all);
  for (int k = 0; k < 3; ++k)
    if (!lq_all[k].empty()) agg[std::string("median_label_over_pred_err_") + lq_keys[k]] = eval::MedianOfFinite(lq_all[k]);
  if (print)
    std::printf("pretrained: median ATE %.3f m (all cameras at one point: %.3f m), median AFE %.2f %%\n"
                "(ATE in m; AFE in %%; PE: pairwise point error, Eq. 11-12; ATE 1pt: the ATE of a trajectory collapsed "
                "to one point; cover: pseudo-label share; GA/1pt: the ATE of the calibration frames' alignment, the "
                "geometry of the pseudo-labels, over that of those frames collapsed to one point; LP1s, LP2s: the "
                "pseudo-labels' point error over the pretrained predictions' on the same selected pixels, view 1 and "
                "view 2, and LP2 the same on every view-2 pixel: below 1, the labels know better than the model)\n"
                "median label/prediction error: view 1 selected %.2f, view 2 selected %.2f, view 2 all %.2f\n",
                eval::MedianOfFinite(ate_pre_all), eval::MedianOfFinite(ate_collapsed_all), eval::MedianOfFinite(afe_pre_all), eval::MedianOfFinite(lq_all[0]),
                eval::MedianOfFinite(lq_all[1]), eval::MedianOfFinite(lq_all[2]));
  std::vector<std::pair<std::string, std::string>> models = {{"pretrained", "pretrained"}};
  for (const auto& v : variants) models.emplace_back(v.key, v.label);
  for (const auto& [key, label] : models) {
    if (along_all[key].empty()) continue;
    const double along = eval::MedianOfFinite(along_all[key]), cross = eval::MedianOfFinite(cross_all[key]),
                 step = eval::MedianOfFinite(step_all[key]);
    agg["trajectory_" + key] = {{"median_ate_along_m", along}, {"median_ate_cross_m", cross},
                                {"median_step_err", step}};
    if (print)
      std::printf("%-22s ATE along the travel %.2f m, across it %.2f m, test-frame step lengths off by %.0f %% "
                  "(medians)\n",
                  label.c_str(), along, cross, 100.0 * step);
  }
  summary["aggregate"] = agg;
  return summary;
}

// The segments of the study: synthesized once, reused by reruns and shards.
StatusOr<std::vector<SegmentEntry>> StudySegments(const StudyOptions& o, const fs::path& out) {
  const std::string list = (out / "segments" / "segments.txt").string();
  if (!fs::exists(list)) {
    if (o.summary_only) return NotFound(list + ": no study segments yet (run without --summary-only)");
    if (o.num_shards > 1 && o.shard != 0)
      return FailedPrecondition(list + ": shard 0 synthesizes the segments; start it first");
    data::SynthOptions so;
    ASSIGN_OR_RETURN(so.domain, data::ParseSynthDomain(o.domain));
    so.frames = o.frames;
    so.seed = o.seed;
    so.threads = std::max(1u, std::thread::hardware_concurrency());
    if (std::sscanf(o.size.c_str(), "%dx%d", &so.width, &so.height) != 2)
      return InvalidArgument("--size '" + o.size + "' must be WxH");
    RETURN_IF_ERROR(so.Validate());
    std::cerr << "study: synthesizing " << o.segments << " " << o.domain << " segments (seed " << o.seed << ", "
              << o.frames << " frames, " << o.size << ")\n";
    auto set = data::WriteSynthSet((out / "segments").string(), o.segments, so);
    if (!set.ok()) return set.status();
  }
  ASSIGN_OR_RETURN(auto entries, ReadSegmentList(list));
  if (static_cast<int>(entries.size()) > o.segments) entries.resize(static_cast<size_t>(o.segments));
  return entries;
}

int RunStudy(const StudyOptions& o) {
  const fs::path out = fs::absolute(o.out);
  auto segments = StudySegments(o, out);
  if (!segments.ok()) {
    std::cerr << "fleetcal study: " << segments.status().message() << "\n";
    return segments.status().code() == StatusCode::kInvalidArgument ? kExitUsage : kExitFailed;
  }
  const std::string results_dir = (out / "results").string();
  if (o.prepare_only) return kExitOk;
  if (!o.summary_only) {
    json config = json::object();
    if (!o.config.empty()) {
      auto text = ReadFile(o.config);
      config = text.ok() ? json::parse(*text, nullptr, false) : json();
      if (!config.is_object()) {
        std::cerr << "fleetcal study: " << o.config << " is not a readable JSON object\n";
        return kExitUsage;
      }
    }
    if (!o.model.empty()) config["model"] = fs::absolute(o.model).string();
    if (!config.contains("threads")) config["threads"] = o.threads;
    json calib = config, raw = config, gt = config;
    if (!calib.contains("pseudo")) calib["pseudo"] = json::object();
    calib["pseudo"]["select"] = "calibrated";
    if (!raw.contains("pseudo")) raw["pseudo"] = json::object();
    raw["pseudo"]["select"] = "raw";
    // The paper's DUSt3R-GT-FT: fine-tuning on the ground truth of the
    // calibration frames, every pixel that has it (the method's selection
    // would starve the pair's motion of labels as much as the method's).
    if (!gt.contains("pseudo")) gt["pseudo"] = json::object();
    gt["pseudo"]["select"] = "calibrated";
    gt["pseudo"]["source"] = "ground_truth_all";
    // Validated once, before any work; the canonical form is what gets hashed.
    auto parsed = jobs::RunConfig::FromJson(calib);
    if (!parsed.ok() || !jobs::RunConfig::FromJson(raw).ok() || !jobs::RunConfig::FromJson(gt).ok()) {
      std::cerr << "fleetcal study: run config: " << parsed.status().message() << "\n";
      return kExitUsage;
    }
    const std::string config_hash = parsed->Hash();
    if (!MakeDirs(results_dir).ok()) {
      std::cerr << "fleetcal study: cannot create " << results_dir << "\n";
      return kExitFailed;
    }
    // The pretrained evaluation is shared by the variants and by reruns.
    setenv("FLEETCAL_CACHE_DIR", (out / "cache").c_str(), 1);
    // Variant-major: every segment's main result before any ablation, so a run
    // cut short still has the headline figures.
    std::vector<std::pair<std::string, const json*>> variants = {{"calibrated", &calib}};
    if (o.ablation) variants.push_back({"raw", &raw});
    if (o.upper_bound) variants.push_back({"gt", &gt});
    if (o.ablation_only) variants = {{"raw", &raw}};
    for (const auto& [variant, cfg] : variants) {
      for (size_t k = 0; k < segments->size(); ++k) {
        if (static_cast<int>(k % static_cast<size_t>(o.num_shards)) != o.shard) continue;
        const SegmentEntry& seg = (*segments)[k];
        const std::string result_file = results_dir + "/" + seg.scene + ".json";
        json result = json::object();
        if (auto text = ReadFile(result_file); text.ok()) {
          result = json::parse(*text, nullptr, false);
          if (!result.is_object() || result.value("config_sha256", std::string()) != config_hash)
            result = json::object();
        }
        if (result.contains(variant)) continue;
        if (o.ablation_only && !result.contains("calibrated")) continue;
        result["scene"] = seg.scene;
        result["config_sha256"] = config_hash;
        result["config"] = parsed->ToJson();
        std::cerr << "study: segment " << k + 1 << "/" << segments->size() << " " << seg.scene
                  << ", pseudo-labels by " << variant << " confidence\n";
        auto r = CalibrateAndEvaluate(seg, *cfg, calib, (out / "work" / seg.scene).string(), variant);
        if (!r.ok()) {
          std::cerr << "fleetcal study: " << r.status().ToString() << "\n";
          return r.status().code() == StatusCode::kInvalidArgument ? kExitUsage : kExitFailed;
        }
        result[variant] = *r;
        if (Status st = WriteFileAtomic(result_file, result.dump(2)); !st.ok()) {
          std::cerr << "fleetcal study: " << st.ToString() << "\n";
          return kExitFailed;
        }
        const json& m = (*r)["evaluate"];
        std::cerr << "study: " << seg.scene << " " << variant << ": ATE " << m.value("pretrained/ate_m", NAN)
                  << " -> " << m.value("calibrated/ate_m", NAN) << " m, " << (*r)["seconds_calibrate"].get<double>()
                  << " s calibrate, " << (*r)["seconds_evaluate"].get<double>() << " s evaluate\n";
      }
    }
  }
  json summary = Summarize(*segments, results_dir, (out / "work").string(), true);
  if (!o.json_out.empty()) {
    if (Status st = WriteFileAtomic(o.json_out, summary.dump(2)); !st.ok()) {
      std::cerr << "fleetcal study: " << st.ToString() << "\n";
      return kExitFailed;
    }
  }
  return kExitOk;
}

Command kStudy("study",
               "Held-out science check: synthesize segments of a shifted domain, calibrate and evaluate each "
               "in-process, print ATE/AFE pretrained vs calibrated (and the raw-confidence ablation)",
               [](CLI::App* app) -> RunFn {
                 auto o = std::make_shared<StudyOptions>();
                 auto shard = std::make_shared<std::string>("0/1");
                 app->add_option("--out", o->out, "working folder (segments/, results/, work/, cache/)")
                     ->capture_default_str();
                 app->add_option("--segments", o->segments, "segments to synthesize and study")->capture_default_str();
                 app->add_option("--domain", o->domain, "day, dusk, night, fog or truck")->capture_default_str();
                 app->add_option("--seed", o->seed, "synthesis seed (pretraining used 100, its held-out lists 200)")
                     ->capture_default_str();
                 app->add_option("--frames", o->frames, "frames per segment")->capture_default_str();
                 app->add_option("--size", o->size, "rendered WxH")->capture_default_str();
                 app->add_option("--config", o->config, "run config JSON (default: the run config defaults)");
                 app->add_option("--model", o->model, "base weights (default: the shipped tiny model)");
                 app->add_flag("--ablation", o->ablation, "also select pseudo-labels by raw confidence (Fig. 7a-b)");
                 app->add_flag("--upper-bound", o->upper_bound,
                               "also fine-tune on the calibration frames' ground truth, every pixel (DUSt3R-GT-FT)");
                 app->add_flag("--ablation-only", o->ablation_only,
                               "only the ablation, on segments whose main result exists");
                 app->add_option("--threads", o->threads, "torch threads (0: all cores)")->capture_default_str();
                 app->add_option("--shard", *shard, "K/N: this process takes segments k with k mod N = K")
                     ->capture_default_str();
                 app->add_flag("--summary-only", o->summary_only, "print the table of finished segments only");
                 app->add_flag("--prepare", o->prepare_only, "synthesize the segments and stop (run before shards)");
                 app->add_option("--json", o->json_out, "also write the summary JSON here");
                 return [o, shard]() -> int {
                   char slash = 0;
                   if (std::sscanf(shard->c_str(), "%d%c%d", &o->shard, &slash, &o->num_shards) != 3 || slash != '/' ||
                       o->num_shards < 1 || o->shard < 0 || o->shard >= o->num_shards) {
                     std::cerr << "fleetcal study: --shard must be K/N with 0 <= K < N\n";
                     return kExitUsage;
                   }
                   if (o->segments < 1 || o->frames < 1 || o->threads < 0) {
                     std::cerr << "fleetcal study: --segments and --frames must be >= 1, --threads >= 0\n";
                     return kExitUsage;
                   }
                   return RunStudy(*o);
                 };
               });

}  // namespace
}  // namespace fleetcal::tools
