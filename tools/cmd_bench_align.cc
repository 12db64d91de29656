// fleetcal bench align: the plain (official-equivalent) and the robust LoRA3D
// aligner on a benchmark file, scored against its ground truth, beside the
// official DUSt3R result stored in the file; then the same two with Ceres as
// the inner solver (optimizer_ceres.cc), same options and threads, in the same
// process, with the time ratio to the solver of the first rows.
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "jobs/align/benchmark_io.h"
#include "jobs/align/optimizer_ceres.h"
#include "jobs/eval/align_benchmark.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct BenchAlignOptions {
  std::string input;
  int threads = 1;
  int repeat = 3;
  std::string device = "cpu";
  std::string solver = "auto";
  // The pseudo-label selection (the run config's pseudo.*), as the calibrate job runs it.
  double cutoff = 1.5;
  double keep_fraction = 0.0;
  std::string keep_by = "scene";
  std::string select = "calibrated";
  // The Ceres comparison rows: same accuracy at 119-174x the CPU time of the
  // Eigen solver on ga_64x48 (docs/DESIGN.md), so a cross-check asked for.
  bool ceres = false;
  bool json = false;
};

// Best wall time of `repeat` runs (the machine is shared); figures of the last.
StatusOr<eval::AlignerFigures> Measure(const align::AlignBenchmark& bench, const align::AlignOptions& o,
                                       int repeat, align::Optimizer optimize = nullptr) {
  StatusOr<eval::AlignerFigures> best = eval::EvaluateAligner(bench, o, optimize);
  if (!best.ok()) return best;
  for (int k = 1; k < repeat; ++k) {
    ASSIGN_OR_RETURN(eval::AlignerFigures f, eval::EvaluateAligner(bench, o, optimize));
    best->seconds = std::min(best->seconds, f.seconds);
    best->cpu_seconds = std::min(best->cpu_seconds, f.cpu_seconds);
  }
  return best;
}

// The aligner options the rows run: the run config's pseudo-label selection,
// the solver, threads and device; robust or plain.
align::AlignOptions RowOptions(const BenchAlignOptions& opt, bool robust) {
  align::AlignOptions o;
  o.robust = robust;
  o.pseudo_labels.cutoff = opt.cutoff;
  o.pseudo_labels.keep_fraction = opt.keep_fraction;
  o.pseudo_labels.keep_by = opt.keep_by == "view" ? align::KeepBy::kView : align::KeepBy::kScene;
  o.pseudo_labels.score =
      opt.select == "raw" ? align::PseudoLabelScore::kRaw : align::PseudoLabelScore::kCalibrated;
  if (opt.solver == "eigen") o.solver = align::AlignSolver::kEigen;
  if (opt.solver == "torch") o.solver = align::AlignSolver::kTorch;
  o.threads = opt.threads;
  o.device = opt.device;
  return o;
}

struct BenchRows {
  eval::OfficialFigures official;
  eval::AlignerFigures plain, robust;              // the solver --solver picks
  eval::AlignerFigures ceres_plain, ceres_robust;  // with --ceres
};

StatusOr<BenchRows> MeasureRows(const align::AlignBenchmark& bench, const BenchAlignOptions& opt) {
  BenchRows rows;
  auto official = eval::EvaluateOfficial(bench);
  if (!official.ok()) return official.status().WithContext("official result");
  rows.official = *official;
  // --solver ceres: the first rows with the Ceres inner solver too.
  const align::Optimizer first = opt.solver == "ceres" ? align::OptimizeAlignmentCeres : nullptr;
  ASSIGN_OR_RETURN(rows.plain, Measure(bench, RowOptions(opt, false), opt.repeat, first));
  ASSIGN_OR_RETURN(rows.robust, Measure(bench, RowOptions(opt, true), opt.repeat, first));
  if (opt.ceres) {
    ASSIGN_OR_RETURN(rows.ceres_plain, Measure(bench, RowOptions(opt, false), opt.repeat, align::OptimizeAlignmentCeres));
    ASSIGN_OR_RETURN(rows.ceres_robust, Measure(bench, RowOptions(opt, true), opt.repeat, align::OptimizeAlignmentCeres));
  }
  return rows;
}

nlohmann::json FiguresJson(const eval::AlignerFigures& f) {
  return {{"seconds", f.seconds},
          {"cpu_seconds", f.cpu_seconds},
          {"ate_m", f.ate_m},
          {"afe_pct", f.afe_pct},
          {"depth_rel_err", f.depth_rel_err},
          {"iterations", f.iterations},
          {"auc_calibrated", f.auc_calibrated},
          {"auc_raw", f.auc_raw},
          {"pseudo_coverage", f.pseudo_coverage},
          {"pseudo_outlier_frac", f.pseudo_outlier_frac}};
}

void PrintJson(const BenchRows& rows, const BenchAlignOptions& opt) {
  nlohmann::json j;
  j["official"] = {{"ate_m", rows.official.ate_m}, {"afe_pct", rows.official.afe_pct}};
  j["plain"] = FiguresJson(rows.plain);
  j["robust"] = FiguresJson(rows.robust);
  if (opt.ceres) {
    j["ceres_plain"] = FiguresJson(rows.ceres_plain);
    j["ceres_robust"] = FiguresJson(rows.ceres_robust);
    j["ceres_over_first_cpu_time"] = {{"plain", rows.ceres_plain.cpu_seconds / rows.plain.cpu_seconds},
                                      {"robust", rows.ceres_robust.cpu_seconds / rows.robust.cpu_seconds}};
  }
  std::cout << j.dump() << "\n";
}

void PrintRow(const char* name, const eval::AlignerFigures& f) {
  std::printf(
      "%-8s  %.3f s wall, %.3f s CPU (%d it)  ATE %.4f m  AFE %.3f %%  depth err %.4f  rel rot %.3f deg  "
      "AUC w %.4f (raw C %.4f)  pseudo-labels %.1f %% of pixels, %.3f %% outliers\n",
      name, f.seconds, f.cpu_seconds, f.iterations, f.ate_m, f.afe_pct, f.depth_rel_err, f.rre_mean_deg,
      f.auc_calibrated, f.auc_raw, 100.0 * f.pseudo_coverage, 100.0 * f.pseudo_outlier_frac);
}

void PrintText(const BenchRows& rows, const align::AlignBenchmark& bench, const BenchAlignOptions& opt) {
  std::printf("input %s: %d views, %zu pairs, %dx%d, %s, %d thread(s), best of %d\n", opt.input.c_str(),
              bench.problem.num_views, bench.problem.edges.size(), bench.problem.width, bench.problem.height,
              opt.device.c_str(), opt.threads, opt.repeat);
  const std::string rule = opt.keep_fraction > 0
                               ? "the top " + std::to_string(opt.keep_fraction) + " by " + opt.keep_by
                               : "above " + std::to_string(opt.cutoff);
  std::printf("pseudo-labels: %s score, %s\n", opt.select.c_str(), rule.c_str());
  if (rows.official.present)
    std::printf("official  ATE %.4f m  AFE %.3f %%\n", rows.official.ate_m, rows.official.afe_pct);
  PrintRow("plain", rows.plain);
  PrintRow("robust", rows.robust);
  std::printf("robust / plain time: %.2fx\n", rows.robust.seconds / rows.plain.seconds);
  if (!opt.ceres) return;
  PrintRow("plain-c", rows.ceres_plain);
  PrintRow("robust-c", rows.ceres_robust);
  std::printf("ceres / %s CPU time: plain %.2fx, robust %.2fx (wall: %.2fx, %.2fx)\n", opt.solver.c_str(),
              rows.ceres_plain.cpu_seconds / rows.plain.cpu_seconds,
              rows.ceres_robust.cpu_seconds / rows.robust.cpu_seconds, rows.ceres_plain.seconds / rows.plain.seconds,
              rows.ceres_robust.seconds / rows.robust.seconds);
}

int RunBenchAlign(const BenchAlignOptions& opt) {
  auto bench = align::LoadAlignBenchmark(opt.input);
  if (!bench.ok()) {
    std::cerr << "bench align: " << bench.status() << "\n";
    return kExitUsage;
  }
  auto rows = MeasureRows(*bench, opt);
  if (!rows.ok()) {
    std::cerr << "bench align: " << rows.status() << "\n";
    return kExitFailed;
  }
  if (opt.json) {
    PrintJson(*rows, opt);
  } else {
    PrintText(*rows, *bench, opt);
  }
  return kExitOk;
}

const Command kBenchAlign(
    "bench align", "Plain vs robust global alignment on a benchmark file (ATE, AFE, calibration, speed)",
    [](CLI::App* app) -> RunFn {
      auto o = std::make_shared<BenchAlignOptions>();
      app->add_option("--input", o->input, "benchmark safetensors (format of ga_64x48.safetensors)")
          ->required();
      app->add_option("--threads", o->threads, "solver threads")->capture_default_str()->check(CLI::PositiveNumber);
      app->add_option("--repeat", o->repeat, "runs per aligner; the best time is reported")
          ->capture_default_str()
          ->check(CLI::PositiveNumber);
      app->add_option("--device", o->device, "cpu (Eigen solver) or cuda[:N] (libtorch solver)")
          ->capture_default_str();
      app->add_option("--solver", o->solver, "auto (Eigen on cpu, libtorch elsewhere), eigen, torch or ceres")
          ->capture_default_str()
          ->check(CLI::IsMember({"auto", "eigen", "torch", "ceres"}));
      app->add_flag("--ceres,!--no-ceres", o->ceres,
                    "also run both aligners with the Ceres inner solver and print the time ratio (minutes)");
      app->add_option("--cutoff", o->cutoff, "pseudo-label cutoff (pseudo.cutoff)")->capture_default_str();
      app->add_option("--keep-fraction", o->keep_fraction, "keep this top fraction instead (pseudo.keep_fraction)")
          ->capture_default_str()
          ->check(CLI::Range(0.0, 1.0));
      app->add_option("--keep-by", o->keep_by, "scene or view (pseudo.keep_by)")
          ->capture_default_str()
          ->check(CLI::IsMember({"scene", "view"}));
      app->add_option("--select", o->select, "calibrated or raw (pseudo.select)")
          ->capture_default_str()
          ->check(CLI::IsMember({"calibrated", "raw"}));
      app->add_flag("--json", o->json, "print one JSON object");
      return [o] { return RunBenchAlign(*o); };
    });

}  // namespace
}  // namespace fleetcal::tools
