// The stages both job handlers chain: load and pre-process frames of a segment,
// predict DUSt3R point maps for a pair graph, align them globally. calibrate
// then turns the alignment into pseudo-labels and an adapter; evaluate measures
// the alignment against ground truth.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <torch/torch.h>

#include "common/job.h"
#include "common/status.h"
#include "jobs/align/align.h"
#include "jobs/data/segment.h"
#include "jobs/model/dust3r.h"
#include "jobs/run_config.h"

namespace fleetcal::jobs {

// Frames of one segment at the model's resolution.
struct ViewSet {
  std::string scene;
  std::vector<int> positions;         // into Segment::frames
  std::vector<torch::Tensor> images;  // [3, H, W] in [-1, 1], on the CPU
  std::vector<cv::Mat> rgb;           // [H, W] CV_8UC3 RGB, for point colours
  int height = 0;
  int width = 0;
  // Ground truth at the model's resolution, when the segment has it.
  std::vector<double> gt_focal;                 // pixels, after resize
  std::vector<Eigen::Matrix4d> gt_world_from_cam;
  std::vector<cv::Mat> gt_depth;                // [H, W] CV_32F metres, 0 = none
  std::vector<double> timestamps;
};

// Reads, resizes (long side `image_size`) and centre-crops the frames as the
// official loader does, and carries the ground truth through the same resize
// and crop (focal scaled, depth resampled nearest).
StatusOr<ViewSet> LoadViews(const data::Segment& segment, const std::vector<int>& positions,
                            int image_size, int patch_size);

// The points of depth map `depth_j` ([H, W] CV_32F metres, 0 = none; a
// pinhole of focal `focal_j` with the principal point at the image centre, as
// the aligner models it) in camera i's frame ([H*W*3]), and where they are
// valid (depth > 0).
void PointsInCam(const cv::Mat& depth_j, double focal_j, const Eigen::Matrix4d& cam_i_from_cam_j,
                 std::vector<float>* pts, std::vector<uint8_t>* valid);

// Ground-truth points of view j in camera i's frame ([H*W*3]) and where they
// are valid (ground-truth depth > 0). Needs the views' GT depth, focal, poses.
void GtPointsInCam(const ViewSet& v, int i, int j, std::vector<float>* pts, std::vector<uint8_t>* valid);

// The calibration / test split of a segment of `num_frames` frames under the
// run config (the first calib_split frames calibrate).
data::Split SplitOfConfig(size_t num_frames, const RunConfig& cfg);

// The long side the jobs resize frames to: image_size, or the model's own.
int ModelImageSize(const RunConfig& cfg, const model::Dust3rConfig& model);

// The evaluate job's test frames of a segment of `num_frames` frames: every
// eval.every-th frame of the test split (after calib_split), at most
// eval.max_frames.
std::vector<int> TestPositions(size_t num_frames, const RunConfig& cfg);

// Ordered edges of the pair graph: "complete" (all ordered pairs), "swin-K"
// (each view with its K successors in sequence, both directions) or "seq-K"
// (the same pairs in time order only, the earlier view first: for a model
// trained on time-ordered pairs, `fleetcal pretrain --order time`). Views are
// in the order of their frame positions.
StatusOr<std::vector<std::pair<int, int>>> PairGraph(int num_views, const std::string& graph);

// DUSt3R on every edge; the predictions laid out for the aligner.
StatusOr<align::AlignProblem> PredictPairs(model::Dust3rImpl& model, const ViewSet& views,
                                           const std::vector<std::pair<int, int>>& edges,
                                           const std::string& device, JobContext* context,
                                           const std::string& stage);

// The aligner and pseudo-label selection of a run config, on the config's
// device (ResolveDevice) with its threads (ResolveThreads).
align::AlignOptions MakeAlignOptions(const RunConfig& config);

// The base model of a run config: config.model, or the shipped tiny model
// (jobs/model/weights/) found next to the executable or the working folder.
struct BaseModel {
  std::shared_ptr<model::Dust3rImpl> net;
  std::string weights_path;
  std::string sha256;  // of the weights file: the adapter's lineage
  // Eq. 13's alpha the model was trained with (fleetcal_conf_alpha in its
  // safetensors metadata; DUSt3R's 0.2 when absent).
  double conf_alpha = 0.2;
};
StatusOr<BaseModel> LoadBaseModel(const RunConfig& config, const std::string& device);

// "auto" -> "cuda:0" when torch sees CUDA, else "cpu"; anything else as is.
std::string ResolveDevice(const std::string& device);
// A run config's thread count: 0 = all cores.
int ResolveThreads(int threads);
// Sets torch's intra-op threads (0 = all cores): it starts at 1 otherwise.
void SetTorchThreads(int threads);

// Reads the run config of a job spec ({"config": {...}}).
StatusOr<RunConfig> ConfigOfSpec(const JobSpec& spec);

struct SegmentRef {
  std::string scene;
  std::string path;
};
StatusOr<std::vector<SegmentRef>> SegmentsOfSpec(const JobSpec& spec);

// MakeAlignOptions for these views: with align.focal "known", each view's
// focal fixed to the segment's intrinsics at the views' size (views.gt_focal);
// a segment without intrinsics is an InvalidArgument naming the scene and
// segment.
StatusOr<align::AlignOptions> AlignOptionsForViews(const RunConfig& config, const ViewSet& views,
                                                   const SegmentRef& segment);

}  // namespace fleetcal::jobs
