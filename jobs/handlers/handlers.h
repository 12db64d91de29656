// The product job kinds: "calibrate" (LoRA3D self-calibration of one scene or
// a group of scenes, producing an adapter) and "evaluate" (pretrained vs
// calibrated model on a scene's test split).
//
// Job specs (built by the scheduler's run graph):
//   calibrate: {"run", "segments": [{"scene", "path"}...], "config": {run config}}
//   evaluate:  {"run", "segments": [{"scene", "path"}], "calibrate_job", "config",
//               "inputs": {"adapter": {"sha256", "name", "path"}}}
// The worker fetches each input by checksum and fills in its local "path"
// before calling the handler.
#pragma once

#include "common/job.h"

namespace fleetcal::jobs {

StatusOr<JobResult> RunCalibrate(const JobSpec& spec, JobContext& context);
StatusOr<JobResult> RunEvaluate(const JobSpec& spec, JobContext& context);

// Registers both kinds.
void RegisterJobHandlers(HandlerRegistry& registry);

}  // namespace fleetcal::jobs
