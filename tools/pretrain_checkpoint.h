// A pretraining run's checkpoint: the weights with their config, the AdamW
// state, the completion head (croco) and the step, each written to a
// temporary name and renamed, so that `fleetcal pretrain --resume` always
// finds a whole checkpoint.
#pragma once

#include <string>

#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/dust3r.h"
#include "jobs/train/croco.h"
#include "tools/pretrain_options.h"

namespace fleetcal::tools {

// Where a run keeps its state; written to temporary names and renamed, so a
// kill mid-save leaves the previous checkpoint whole.
struct CheckpointFiles {
  std::string weights, config, optimizer, state, curve;
  std::string completion_head;  // croco: the pixel head, not part of the model's state dict
  explicit CheckpointFiles(const std::string& out)
      : weights(out + ".safetensors"),
        config(out + ".json"),
        optimizer(out + ".optim.pt"),
        state(out + ".state.json"),
        curve(out + "_curve.csv"),
        completion_head(out + ".completion_head.pt") {}
};

// Writes what `what` (a torch module or optimizer) saves to `path`, as one
// torch archive.
template <typename T>
Status SaveArchive(T& what, const std::string& path) {
  try {
    torch::serialize::OutputArchive archive;
    what.save(archive);
    archive.save_to(path);
  } catch (const c10::Error& e) {
    return Internal(path + ": " + e.what_without_backtrace());
  }
  return Status::Ok();
}

// Loads `what` from the archive at `path`, its tensors onto `device`.
template <typename T>
Status LoadArchive(T& what, const std::string& path, const torch::Device& device) {
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(path, device);
    what.load(archive);
  } catch (const c10::Error& e) {
    return InvalidArgument(path + ": " + e.what_without_backtrace());
  }
  return Status::Ok();
}

// Writes the checkpoint of `net` (and `head`, when not null) and `opt` at
// `step` after `seconds` of training, under o.out.
Status SaveRun(model::Dust3rImpl& net, train::CompletionHeadImpl* head, torch::optim::AdamW& opt,
               const PretrainOptions& o, int step, double seconds, const torch::Device& device);

// Where a saved run stands.
struct ResumeState {
  int step = 0;
  double seconds = 0;
};

// The saved step and training time of the run at o.out.
StatusOr<ResumeState> ReadResumeState(const PretrainOptions& o);

}  // namespace fleetcal::tools
