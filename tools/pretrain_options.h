// The options of one `fleetcal pretrain` run (tools/cmd_pretrain.cc parses
// them; its checkpoint records them as a command line).
#pragma once

#include <cstdint>
#include <sstream>
#include <string>
#include <vector>

#include "tools/pretrain_pairs.h"

namespace fleetcal::tools {

struct PretrainOptions {
  std::string train_list;
  std::vector<std::string> eval_lists;
  std::string out;   // prefix: <out>.safetensors, .json, .optim.pt, .state.json, _curve.csv
  std::string init;  // start from these weights (a new run: fresh optimizer, step 0)
  bool resume = false;
  int steps = 3000;  // planned steps of the schedule
  int batch = 8;
  double lr = 3e-4;
  double min_lr = 1e-6;
  int warmup = 100;
  double weight_decay = 0.05;
  double conf_alpha = 0.2;
  int width = 128;
  int height = 96;
  bool size_given = false;  // --size with --init: the loaded model's input changes to it
  GapSampler gaps;
  PairOrder order = PairOrder::kRandom;
  std::string order_name = "random";
  int max_frames = 0;  // per segment, 0 = all
  std::vector<int> eval_gaps = {1, 5, 10, 20};
  int eval_pairs = 32;  // per gap
  int eval_every = 500;
  int log_every = 25;
  int save_every = 250;
  double max_minutes = 0;  // stop (and save) after this much training in this process
  uint64_t seed = 0;
  int threads = 2;
  std::string device = "cpu";
  int enc_dim = 192, enc_depth = 4, enc_heads = 4;
  int dec_dim = 128, dec_depth = 3, dec_heads = 4;
  // "3d": DUSt3R's confidence-aware 3D loss (Eq. 13). "croco": cross-view
  // completion (jobs/train/croco.h), which teaches the decoder to match before
  // a 3D run starts from its weights. "3d+croco": both in one step (the 3D
  // loss of the pair + croco_weight times the completion loss of its masked
  // copy), so that the decoder keeps using the partner while it learns 3D.
  std::string objective = "3d";
  double mask_ratio = 0.9;     // croco, 3d+croco: share of view 1's patches masked
  double croco_weight = 1.0;   // 3d+croco: the completion loss's weight
  std::string init_head;       // croco, 3d+croco: start a new run from this completion head
  bool completion() const { return objective == "croco" || objective == "3d+croco"; }  // a completion head
  bool regression() const { return objective == "3d" || objective == "3d+croco"; }     // the 3D loss
  bool joint() const { return objective == "3d+croco"; }                                // both at once
};

// The command line that starts this run afresh (the checkpoint records it).
inline std::string CommandLine(const PretrainOptions& o) {
  std::ostringstream s;
  s << "fleetcal pretrain --train " << o.train_list;
  for (const auto& e : o.eval_lists) s << " --eval " << e;
  s << " --out " << o.out << " --steps " << o.steps << " --batch " << o.batch << " --lr " << o.lr << " --min-lr "
    << o.min_lr << " --warmup " << o.warmup << " --weight-decay " << o.weight_decay << " --conf-alpha "
    << o.conf_alpha << " --size " << o.width << "x" << o.height << " --min-gap " << o.gaps.min_gap << " --max-gap "
    << o.gaps.max_gap << " --gap-power " << o.gaps.power << " --order " << o.order_name << " --seed " << o.seed
    << " --threads " << o.threads
    << " --enc " << o.enc_dim << "/" << o.enc_depth << "/" << o.enc_heads << " --dec " << o.dec_dim << "/"
    << o.dec_depth << "/" << o.dec_heads;
  if (o.max_frames > 0) s << " --max-frames " << o.max_frames;
  for (size_t k = 0; k < o.eval_gaps.size(); ++k) s << (k ? "," : " --eval-gaps ") << o.eval_gaps[k];
  s << " --eval-pairs " << o.eval_pairs << " --eval-every " << o.eval_every << " --save-every " << o.save_every
    << " --log-every " << o.log_every;
  if (!o.init.empty()) s << " --init " << o.init;
  if (o.max_minutes > 0) s << " --max-minutes " << o.max_minutes;
  if (o.objective != "3d") s << " --objective " << o.objective << " --mask-ratio " << o.mask_ratio;
  if (o.joint()) s << " --croco-weight " << o.croco_weight;
  if (!o.init_head.empty()) s << " --init-head " << o.init_head;
  return s.str();
}

}  // namespace fleetcal::tools
