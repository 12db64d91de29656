// `fleetcal probe`: does a base model relate the two frames of a pair, or does
// it only predict depth? Two measurements on held-out segments:
//  - pairs: at each frame gap, the pairwise point error (Eq. 11 after Eq. 12)
//    of view 1 and view 2 on fixed pairs, beside the error of the best
//    prediction that sees no motion (perfect depth, view 2 left in its own
//    frame). A view-2 error well below the motion-blind one means the model
//    predicts where the second camera is. Beside it, how far off each pair's
//    motion length is against a guess of the typical length at that gap, and
//    its correlation with the true length: whether the model measures how far
//    the camera moved (tools/pair_distance.h).
//  - partner spread: view 1's map beside a near and a far partner; how much
//    it depends on the partner (the only thing a global alignment can fuse)
//    against how wrong it is.
//  - trajectories: the evaluate job's own test frames, pair graph and global
//    alignment with this model (pretrained, no adapter), and the ATE over that
//    of a trajectory collapsed to one point (1: no motion recovered). With
//    --oracle the same alignment runs on the ground truth's point maps instead
//    of the model's: the ATE the pair graph and the aligner reach with perfect
//    pairs, the floor under any base model or adapter. Beside the ATE, how far
//    off the distance between neighbouring test frames is, after the alignment
//    and in each pair's own prediction (by the pair's gap): whether the model
//    measures how far the camera moved or the alignment loses it.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Dense>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "common/segment_list.h"
#include "jobs/data/segment.h"
#include "jobs/eval/metrics.h"
#include "jobs/handlers/pipeline.h"
#include "jobs/run_config.h"
#include "tools/command.h"
#include "tools/pair_distance.h"
#include "tools/pretrain_pairs.h"

namespace fleetcal::tools {
namespace {

using nlohmann::json;

struct ProbeOptions {
  std::string model;  // empty: the run config's (the shipped model)
  std::string config;
  std::string pairs_list;
  std::string ate_list;
  std::vector<int> gaps = {1, 5, 10, 15, 20, 25};
  int pairs_per_gap = 32;
  FrameWindow window;  // of each --pairs segment
  std::string order = "random";
  int batch = 8;
  int threads = 2;
  bool json = false;
  bool oracle = false;
};

struct TrajectoryProbe {
  std::string scene;
  double ate_m = NAN;
  double collapsed_m = NAN;
  double step_err = NAN;  // the aligned trajectory's (eval::AteResult::step_length_err)
  // The same error of each pair's own prediction, before the alignment
  // chains the pairs, by the edge's gap in test frames (1: neighbours).
  std::map<int, double> pair_step_err;
};

// How far each pair's own prediction puts camera j from camera i, against
// the truth, as a relative error averaged per gap (j - i) of the edges
// (tools/pair_distance.h measures each pair's motion length and the error).
std::map<int, double> PairStepErrors(const jobs::ViewSet& views, const align::AlignProblem& problem) {
  std::map<int, std::pair<std::vector<double>, std::vector<double>>> lengths;  // gap: predicted, true
  for (const auto& e : problem.edges) {
    std::vector<float> gt_i, gt_j;
    std::vector<uint8_t> valid_i, valid_j;
    jobs::GtPointsInCam(views, e.i, e.i, &gt_i, &valid_i);
    jobs::GtPointsInCam(views, e.i, e.j, &gt_j, &valid_j);
    std::vector<float> gt_z(valid_i.size());
    for (size_t k = 0; k < gt_z.size(); ++k) gt_z[k] = gt_i[3 * k + 2];
    const PairMaps maps{problem.width, problem.height, e.pts_i.data(), e.pts_j.data(), e.conf_j.data(),
                        gt_z.data(),   valid_i.data(), valid_j.data()};
    const Eigen::Matrix4d& wi = views.gt_world_from_cam[e.i];
    const Eigen::Matrix4d& wj = views.gt_world_from_cam[e.j];
    const Eigen::Matrix3d i_from_j = wi.topLeftCorner<3, 3>().transpose() * wj.topLeftCorner<3, 3>();
    const double truth = (wj.topRightCorner<3, 1>() - wi.topRightCorner<3, 1>()).norm();
    const double predicted = PredictedMotionLength(maps, i_from_j, views.gt_focal[e.j]);
    auto& [p, t] = lengths[e.j - e.i];
    p.push_back(predicted);
    t.push_back(truth);
    spdlog::debug("probe: edge {}-{}: predicted step {:.2f} m, true {:.2f} m", e.i, e.j, predicted, truth);
  }
  std::map<int, double> out;
  for (const auto& [gap, pt] : lengths) {
    const MotionLengthSkill skill = MeasureMotionLengthSkill(pt.first, pt.second);
    if (skill.pairs > 0) out[gap] = skill.error;
  }
  return out;
}

// Every edge's maps replaced by the ground truth's, in view i's frame, at a
// confidence (log C = 3) near the top of what the model predicts; a pixel with
// no ground-truth depth keeps the model's point at the lowest confidence.
void ReplaceByGroundTruth(const jobs::ViewSet& views, align::AlignProblem* problem) {
  constexpr float kValidConf = 20.0f;
  constexpr float kInvalidConf = 1.0f;
  for (auto& e : problem->edges) {
    std::vector<float> pts;
    std::vector<uint8_t> valid;
    for (int side = 0; side < 2; ++side) {
      jobs::GtPointsInCam(views, e.i, side == 0 ? e.i : e.j, &pts, &valid);
      std::vector<float>& dst = side == 0 ? e.pts_i : e.pts_j;
      std::vector<float>& conf = side == 0 ? e.conf_i : e.conf_j;
      for (size_t p = 0; p < valid.size(); ++p) {
        conf[p] = valid[p] ? kValidConf : kInvalidConf;
        if (valid[p]) std::copy(pts.begin() + 3 * p, pts.begin() + 3 * p + 3, dst.begin() + 3 * p);
      }
    }
  }
}

// The evaluate job's pretrained path on one segment: test frames, pair graph,
// DUSt3R on every edge (or the ground truth, `oracle`), global alignment, ATE;
// beside it the collapsed ATE.
StatusOr<TrajectoryProbe> ProbeTrajectory(model::Dust3rImpl& net, const SegmentEntry& entry,
                                          const jobs::RunConfig& cfg, const std::string& device,
                                          bool oracle) {
  ASSIGN_OR_RETURN(data::Segment seg, data::ReadSegment(entry.path));
  if (!seg.has_poses()) return InvalidArgument(entry.path + ": no ground-truth poses for the ATE");
  const std::vector<int> positions = jobs::TestPositions(seg.frames.size(), cfg);
  if (positions.size() < 3) return InvalidArgument(entry.path + ": fewer than 3 test frames");
  const auto& mc = net.config();
  const int size = jobs::ModelImageSize(cfg, mc);
  ASSIGN_OR_RETURN(jobs::ViewSet views, jobs::LoadViews(seg, positions, size, mc.patch_size));
  ASSIGN_OR_RETURN(auto edges, jobs::PairGraph(static_cast<int>(views.images.size()), cfg.pair_graph));
  ASSIGN_OR_RETURN(align::AlignProblem problem, jobs::PredictPairs(net, views, edges, device, nullptr, "probe"));
  if (oracle) {
    if (views.gt_depth.empty()) return InvalidArgument(entry.path + ": no ground-truth depth for --oracle");
    ReplaceByGroundTruth(views, &problem);
  }
  // The config's align.focal too: "known" aligns with the segment's intrinsics, as the job does.
  ASSIGN_OR_RETURN(align::AlignOptions align_options,
                   jobs::AlignOptionsForViews(cfg, views, jobs::SegmentRef{seg.id, entry.path}));
  ASSIGN_OR_RETURN(align::AlignResult aligned, align::GlobalAlign(problem, align_options));
  std::vector<Eigen::Matrix4d> est;
  std::vector<Eigen::Vector3d> centres;
  for (const auto& v : aligned.views) est.push_back(v.world_from_cam);
  for (const auto& m : views.gt_world_from_cam) centres.push_back(m.topRightCorner<3, 1>());
  ASSIGN_OR_RETURN(eval::AteResult ate, eval::ComputeAteFromPoses(est, views.gt_world_from_cam));
  TrajectoryProbe t{seg.id, ate.rmse, eval::CollapsedAte(centres), ate.step_length_err, {}};
  if (!views.gt_depth.empty() && views.gt_focal.size() == views.images.size())
    t.pair_step_err = PairStepErrors(views, problem);
  return t;
}

int RunProbe(const ProbeOptions& o) {
  jobs::RunConfig cfg;
  if (!o.config.empty()) {
    auto c = jobs::RunConfig::FromFile(o.config);
    if (!c.ok()) {
      std::cerr << "probe: " << c.status().message() << "\n";
      return kExitUsage;
    }
    cfg = *c;
  }
  if (!o.model.empty()) cfg.model = o.model;
  cfg.threads = o.threads;
  jobs::SetTorchThreads(o.threads);
  const std::string device = jobs::ResolveDevice(cfg.device);
  auto base = jobs::LoadBaseModel(cfg, device);
  if (!base.ok()) {
    std::cerr << "probe: " << base.status().message() << "\n";
    return kExitUsage;
  }
  model::Dust3rImpl& net = *base->net;
  const auto& mc = net.config();
  json out = {{"model", base->weights_path}, {"model_sha256", base->sha256}};

  if (!o.pairs_list.empty()) {
    auto segs =
        LoadCompactList(o.pairs_list, std::max(mc.img_size_w, mc.img_size_h), mc.patch_size, o.window, o.threads);
    if (!segs.ok()) {
      std::cerr << "probe: " << segs.status().message() << "\n";
      return kExitUsage;
    }
    auto order = ParsePairOrder(o.order);
    if (!order.ok()) {
      std::cerr << "probe: --order: " << order.status().message() << "\n";
      return kExitUsage;
    }
    auto per_gap = MeasureAtGaps(net, *segs, o.gaps, o.pairs_per_gap, *order, o.batch, torch::Device(device));
    json rows = json::array();
    if (!o.json)
      std::printf("pairs of %s (%zu segments, frames from %d)\n%5s %6s %8s %8s %14s %8s %10s %10s %6s\n",
                  o.pairs_list.c_str(), segs->size(), o.window.first, "gap", "pairs", "view 1", "view 2",
                  "view 2 blind", "ratio", "length err", "guess err", "corr");
    for (const auto& g : per_gap) {
      const double ratio = g.view2_no_motion > 0 ? g.view2 / g.view2_no_motion : NAN;
      rows.push_back({{"gap", g.gap},
                      {"pairs", g.pairs},
                      {"view1", g.view1},
                      {"view2", g.view2},
                      {"view2_no_motion", g.view2_no_motion},
                      {"ratio", ratio},
                      {"motion_length_err", g.motion.error},
                      {"motion_length_guess_err", g.motion.guess_error},
                      {"motion_length_corr", g.motion.correlation}});
      if (!o.json)
        std::printf("%5d %6d %8.4f %8.4f %14.4f %8.3f %10.3f %10.3f %6.2f\n", g.gap, g.pairs, g.view1, g.view2,
                    g.view2_no_motion, ratio, g.motion.error, g.motion.guess_error, g.motion.correlation);
    }
    out["pairs"] = rows;
    out["first_frame"] = o.window.first;
    // The partner spread at the largest and the smallest gap asked for.
    const int near_gap = *std::min_element(o.gaps.begin(), o.gaps.end());
    const int far_gap = *std::max_element(o.gaps.begin(), o.gaps.end());
    if (far_gap > near_gap) {
      const PartnerSpread spread =
          MeasurePartnerSpread(net, *segs, near_gap, far_gap, o.pairs_per_gap, o.batch, torch::Device(device));
      out["partner_spread"] = {{"near_gap", near_gap}, {"far_gap", far_gap}, {"pairs", spread.pairs},
                               {"spread", spread.spread}, {"view1_error", spread.error}};
      if (!o.json)
        std::printf("view 1 with a partner %d vs %d frames ahead (%d frames): the maps differ by %.4f, their error "
                    "is %.4f (ratio %.3f; a consensus of pairs corrects at most what they disagree on)\n",
                    near_gap, far_gap, spread.pairs, spread.spread, spread.error,
                    spread.error > 0 ? spread.spread / spread.error : NAN);
    }
  }

  if (!o.ate_list.empty()) {
    auto entries = ReadSegmentList(o.ate_list);
    if (!entries.ok()) {
      std::cerr << "probe: " << entries.status().message() << "\n";
      return kExitUsage;
    }
    json rows = json::array();
    std::vector<double> ratios, step_errs, pair_errs[2];
    if (!o.json)
      std::printf("\ntest-frame trajectories of %s (pair graph %s%s)\n%-18s %8s %12s %8s %9s %9s %9s\n",
                  o.ate_list.c_str(), cfg.pair_graph.c_str(), o.oracle ? ", ground-truth point maps" : "", "scene",
                  "ATE m", "collapsed m", "ratio", "step err", "pair gap1", "pair gap2");
    for (const auto& e : *entries) {
      auto t = ProbeTrajectory(net, e, cfg, device, o.oracle);
      if (!t.ok()) {
        std::cerr << "probe: " << o.ate_list << ":" << e.line << ": " << t.status().message() << "\n";
        return kExitFailed;
      }
      const double ratio = t->ate_m / t->collapsed_m;
      ratios.push_back(ratio);
      auto pair_err = [&](int gap) {
        auto it = t->pair_step_err.find(gap);
        return it == t->pair_step_err.end() ? NAN : it->second;
      };
      step_errs.push_back(t->step_err);
      pair_errs[0].push_back(pair_err(1));
      pair_errs[1].push_back(pair_err(2));
      json pair_json = json::object();
      for (const auto& [gap, err] : t->pair_step_err) pair_json[std::to_string(gap)] = err;
      rows.push_back({{"scene", t->scene}, {"ate_m", t->ate_m}, {"collapsed_m", t->collapsed_m}, {"ratio", ratio},
                      {"step_err", t->step_err}, {"pair_step_err", pair_json}});
      if (!o.json)
        std::printf("%-18s %8.3f %12.3f %8.3f %9.3f %9.3f %9.3f\n", t->scene.c_str(), t->ate_m, t->collapsed_m, ratio,
                    t->step_err, pair_err(1), pair_err(2));
    }
    out["trajectories"] = rows;
    out["oracle"] = o.oracle;
    out["median_ate_ratio"] = eval::MedianOfFinite(ratios);
    out["median_step_err"] = eval::MedianOfFinite(step_errs);
    if (!o.json)
      std::printf("median ATE / collapsed: %.3f; step lengths off by %.3f aligned, by %.3f (neighbours) and %.3f "
                  "(two apart) in each pair's own prediction\n",
                  eval::MedianOfFinite(ratios), eval::MedianOfFinite(step_errs), eval::MedianOfFinite(pair_errs[0]),
                  eval::MedianOfFinite(pair_errs[1]));
  }
  if (o.json) std::cout << out.dump() << "\n";
  return kExitOk;
}

Command kProbe("probe", "Measure whether a base model sees the motion between frames (held-out pairs, trajectories)",
               [](CLI::App* app) -> RunFn {
                 auto o = std::make_shared<ProbeOptions>();
                 app->add_option("--model", o->model, "base weights (.safetensors); default: the shipped model");
                 app->add_option("--config", o->config, "run config JSON (pair graph, alignment, image size)");
                 app->add_option("--pairs", o->pairs_list, "segment list of held-out pairs (needs GT depth, poses)");
                 app->add_option("--ate", o->ate_list, "segment list whose test frames are aligned (needs GT poses)");
                 app->add_option("--gaps", o->gaps, "frame gaps of the pairs")->delimiter(',')->capture_default_str();
                 app->add_option("--pairs-per-gap", o->pairs_per_gap, "pairs at each gap")->capture_default_str();
                 app->add_option("--first-frame", o->window.first, "--pairs: frames from this one on")
                     ->check(CLI::NonNegativeNumber)
                     ->capture_default_str();
                 app->add_option("--frames", o->window.count, "--pairs: this many frames (0: to the end)")
                     ->check(CLI::NonNegativeNumber)
                     ->capture_default_str();
                 app->add_option("--order", o->order, "view 1 of a pair: random (either frame) or time (the earlier)")
                     ->capture_default_str();
                 app->add_option("--batch", o->batch, "pairs per forward pass")->capture_default_str();
                 app->add_option("--threads", o->threads, "torch threads")->capture_default_str();
                 app->add_flag("--oracle", o->oracle,
                               "--ate: align the ground truth's point maps instead of the model's (the floor of the "
                               "pair graph and the aligner)");
                 app->add_flag("--json", o->json, "one JSON object");
                 return [o]() -> int {
                   if (o->pairs_list.empty() && o->ate_list.empty()) {
                     std::cerr << "probe: give --pairs LIST, --ate LIST or both\n";
                     return kExitUsage;
                   }
                   if (o->pairs_per_gap < 1 || o->batch < 1 || o->threads < 1) {
                     std::cerr << "probe: --pairs-per-gap, --batch and --threads must be >= 1\n";
                     return kExitUsage;
                   }
                   for (int g : o->gaps)
                     if (g < 1) {
                       std::cerr << "probe: --gaps must be >= 1\n";
                       return kExitUsage;
                     }
                   return RunProbe(*o);
                 };
               });

}  // namespace
}  // namespace fleetcal::tools
