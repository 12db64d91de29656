// The run config: every default of the LoRA3D method (DESIGN.md "The method"),
// so a user can change image size, pair graph, iterations or rank per run with
// `fleetcal submit --config run.json`. Parsed strictly: an unknown key, a wrong
// type or a value out of range is an error naming the key, before anything is
// queued. The canonical JSON (every field, defaults filled) is stored with the
// run and its SHA-256 goes into the lineage of every artifact.
//
// Torch-free on purpose: the submit client validates configs without libtorch.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"

namespace fleetcal::jobs {

struct AlignConfig {
  // The block solver's schedule (jobs/align/optimizer.h), in outer iterations:
  // one is a full update of every pair similarity and every view. At most
  // `iterations` of them (it stops earlier once the loss settles), and Eq. 9
  // replaces the weights every `reweight_every`-th of its robust phase. (The
  // paper's 300 Adam steps with re-weighting every 10th do not translate: the
  // solver is Gauss-Newton, has no learning rate and converges in tens.)
  int iterations = 200;
  int reweight_every = 1;
  // Eq. 9 robustness scale, relative to each pair's own size (residuals are
  // divided by pair scale x mean point distance, Eq. 12). The paper's 0.01 is
  // in the official optimizer's units (pair scales averaging ~0.5), about 0.02
  // relative; 0.04 keeps 34 % of the pixels at 0.009 % outliers on the
  // reference benchmark (jobs/align/align.h has the sweep).
  double mu = 0.04;
  double exclude_below = 0.5;  // weight 0 below this (transformed) confidence
  std::string conf_transform = "log";  // "log" (official conf_trf) or "none"
  bool robust = true;          // false: the plain aligner (weights = confidence)
  // "fit": every view's focal is estimated (Eq. 2) and refined, the paper's
  // self-calibration. "known": fixed to the segment's intrinsics (fx scaled to
  // the model's image size), as DUSt3R's preset_focal, for calibrated rigs;
  // a segment without intrinsics is then an error, and the evaluate job
  // reports no AFE (the focal is an input, not a result).
  std::string focal = "fit";
};

struct PseudoLabelConfig {
  double cutoff = 1.5;                // keep pixels whose weight exceeds this (Eq. 10)
  std::string select = "calibrated";  // "calibrated" or "raw" (the Fig. 7 ablation)
  // 0: the absolute cutoff above (the paper's). > 0: keep this top fraction of
  // each scene's pixels by the selecting score instead, for models whose
  // confidence scale is not DUSt3R's (the shipped tiny model's log-confidence
  // sits near 0.06, so an absolute 1.5 keeps nothing). The cutoff becomes the
  // score at that quantile and pixels strictly above it are kept, so ties at
  // the cutoff (e.g. many weight-0 pixels) keep fewer than the fraction: a
  // pixel of weight 0 is never a label.
  double keep_fraction = 0;
  // Over which pixels keep_fraction's quantile is taken: "scene" (every
  // predicted pixel of the scene at once) or "view" (view 1's maps and view
  // 2's maps each on their own). A model whose cross-view head (view 2, the
  // pair's motion) is less confident than its own-depth head keeps no view-2
  // pixel by the scene's quantile, and then learns no motion at all.
  std::string keep_by = "scene";
  // Where the labels' geometry comes from: "alignment" (the method, Eq. 10),
  // or research upper bounds that need the segment's depth, poses and
  // intrinsics: "ground_truth" (the true geometry at the same selected
  // pixels: what the aligned geometry costs) and "ground_truth_all" (the true
  // geometry at every pixel that has it: the paper's DUSt3R-GT-FT).
  std::string source = "alignment";
};

struct LoraConfig {
  int rank = 16;
  double alpha = 16;
  std::string targets = "attn";  // every attention linear weight
  std::string dtype = "f16";     // adapter storage: "f16" or "f32"
};

struct TrainConfig {
  int epochs = 10;
  int batch = 2;
  double lr = 1e-3;
  double lr_min = 1e-5;  // cosine schedule end, no warm-up
  double weight_decay = 0.01;
  // Eq. 13: C * l_regr - alpha * log C. 0: the base model's own alpha, the
  // one it was trained with (its weights' fleetcal_conf_alpha metadata;
  // DUSt3R's 0.2 when they do not say), so that fine-tuning keeps the scale
  // of the confidence the pseudo-label cutoff and the aligner read.
  double loss_alpha = 0;
  int seed = 0;
};

struct EvalConfig {
  int every = 10;        // every k-th frame of the test split
  int max_frames = 10;   // at most this many test frames (0 = all)
};

struct RunConfig {
  std::string model;           // base weights (.safetensors); empty = the shipped tiny model
  std::string model_config;    // its config JSON; empty = beside the weights
  int calib_split = 100;       // first N frames are the calibration split
  int calib_images = 10;       // sampled from the calibration split
  int sample_seed = 0;
  // How the calibration images are drawn from the split: "random" (the
  // paper: a uniform sample, seed sample_seed) or "even" (every
  // split/calib_images-th frame, the spacing of the test frames).
  std::string calib_sampling = "random";
  int image_size = 0;          // long side in pixels; 0 = the model's own size
  // "complete" (all ordered pairs), "swin-K" (each frame with its K
  // successors, both orders) or "seq-K" (the same pairs, time order only).
  std::string pair_graph = "complete";
  std::string device = "auto";
  int threads = 0;             // torch/solver threads; 0 = all cores
  AlignConfig align;
  PseudoLabelConfig pseudo;
  LoraConfig lora;
  TrainConfig train;
  EvalConfig eval;

  // Parses and validates a JSON object; missing fields keep their defaults.
  static StatusOr<RunConfig> FromJson(const nlohmann::json& j);
  static StatusOr<RunConfig> FromFile(const std::string& path);
  Status Check() const;
  // Every field, defaults filled, keys sorted.
  nlohmann::json ToJson() const;
  // SHA-256 of kHashVersion's tag and ToJson().dump(): the config part of an
  // artifact's lineage.
  std::string Hash() const;
  // Bumped whenever the canonical JSON of a config that behaves the same
  // changes, so that a hash of one scheme never stands for a config of
  // another. 2: align.lr removed, align.iterations and align.reweight_every
  // count solver iterations (version 1 hashed the bare dump).
  static constexpr int kHashVersion = 2;
};

}  // namespace fleetcal::jobs
