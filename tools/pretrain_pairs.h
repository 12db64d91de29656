// Frame pairs with ground-truth point maps for training and probing the base
// model (`fleetcal pretrain`, `fleetcal probe`). Frames go through the jobs' own
// loader (jobs::LoadViews: the official resize and crop, focal carried along)
// and are kept compact, uint8 RGB and uint16 millimetre depth at the model's
// resolution (the native layout's own depth precision), so thousands of short
// segments fit in memory; the points of a pair are back-projected when its
// batch is built, with the aligner's camera model (jobs::PointsInCam).
#pragma once

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>
#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/dust3r.h"
#include "jobs/train/croco.h"
#include "jobs/train/loss.h"
#include "tools/pair_distance.h"

namespace fleetcal::tools {

struct CompactFrame {
  cv::Mat rgb;       // [H, W] CV_8UC3 RGB, as pre-processed for the model
  cv::Mat depth_mm;  // [H, W] CV_16U millimetres, 0 = none
  Eigen::Matrix4d world_from_cam;
};

struct CompactSegment {
  std::string scene;
  double focal = 0;  // pixels at the model's resolution
  std::vector<CompactFrame> frames;
};

// Which frames of a segment to read: `count` frames (0: to the end) from
// `first`. A window late in long segments asks whether a model holds up far
// from where its training segments began.
struct FrameWindow {
  int first = 0;
  int count = 0;
};

// The frames of `window` of the segment at `path`, resized to long side
// `image_size` with whole `patch_size` patches. The segment must carry
// intrinsics, poses and depth, and the window at least 2 frames.
StatusOr<CompactSegment> LoadCompactSegment(const std::string& path, int image_size, int patch_size,
                                            FrameWindow window);
// Every segment of a segment list, read by `threads` threads; an error names
// the list line.
StatusOr<std::vector<CompactSegment>> LoadCompactList(const std::string& list, int image_size, int patch_size,
                                                      FrameWindow window, int threads);

// Frame gaps d in [min_gap, max_gap] drawn with probability proportional to
// d^power (power 0: uniform; 1: toward the large gaps the jobs' pair graphs
// use), capped by the segment's length.
struct GapSampler {
  int min_gap = 1;
  int max_gap = 25;
  double power = 1.0;
  Status Check() const;
  int Sample(std::mt19937_64& rng, int longest) const;
};

// Which frame of a pair is view 1. kRandom: either, with probability 1/2
// (the official training; the model must tell from the images which camera is
// ahead, and the symmetric pair graphs give it both orders). kTime: the
// earlier frame (the sequential pair graphs, "seq-K", give it only that
// order: in a driving segment the frame order is known from the timestamps).
enum class PairOrder { kRandom, kTime };
StatusOr<PairOrder> ParsePairOrder(const std::string& name);  // "random" or "time"

// One pair: frames `first` (view 1) and `second` (view 2) of segment `segment`.
struct PairRef {
  size_t segment = 0;
  int first = 0;
  int second = 0;
  int gap() const { return second > first ? second - first : first - second; }
};

// A random pair of a random segment, in `order`.
PairRef SamplePair(const std::vector<CompactSegment>& segments, const GapSampler& gaps, PairOrder order,
                   std::mt19937_64& rng);
// `count` pairs at exactly `gap` frames, from segments long enough, seeded:
// the same pairs for every model measured (kRandom: every other one reversed).
std::vector<PairRef> FixedPairsAtGap(const std::vector<CompactSegment>& segments, int gap, int count,
                                     PairOrder order, uint64_t seed);

struct PairBatch {
  torch::Tensor img1, img2;  // [B, 3, H, W] in [-1, 1]
  train::PairTargets target;  // both views' points in view 1's frame
  // View 2's points in its own frame: what a model that sees no motion
  // between the frames would predict at best (perfect depth, no pose).
  torch::Tensor pts2_no_motion;
};

PairBatch MakePairBatch(const std::vector<CompactSegment>& segments, const std::vector<PairRef>& pairs,
                        const torch::Device& device);

// The model's pairwise point error (Eq. 11 after Eq. 12) on fixed held-out
// pairs at each of `gaps`, per view, beside that of the best prediction that
// sees no motion (view 2's true points left in its own frame): a model that
// relates the frames scores a view-2 error well below the motion-blind one.
struct GapErrors {
  int gap = 0;
  int pairs = 0;
  double view1 = 0;
  double view2 = 0;
  double view2_no_motion = 0;
  // How well the pairs measure how far the camera moved (tools/pair_distance.h).
  MotionLengthSkill motion;
};
std::vector<GapErrors> MeasureAtGaps(model::Dust3rImpl& net, const std::vector<CompactSegment>& segments,
                                     const std::vector<int>& gaps, int pairs_per_gap, PairOrder order, int batch,
                                     const torch::Device& device);

// Whether view 1's point map depends on its partner: the same view-1 frames
// paired with a near partner (`near_gap` frames ahead) and a far one
// (`far_gap`), each map normalized by its own mean distance (Eq. 12). `spread`
// is the mean distance between the two normalized maps, `error` their mean
// distance to the normalized truth. A global alignment fuses the pairs of a
// view, so it can correct what its pairs disagree on and nothing else: a
// spread far below the error means a consensus of pairs is as wrong as each
// pair, and pseudo-labels from it are no better than the predictions.
struct PartnerSpread {
  int pairs = 0;
  double spread = 0;
  double error = 0;
};
PartnerSpread MeasurePartnerSpread(model::Dust3rImpl& net, const std::vector<CompactSegment>& segments,
                                   int near_gap, int far_gap, int count, int batch, const torch::Device& device);

// Cross-view completion (jobs/train/croco.h) on the fixed held-out pairs of
// every gap, the same masks for every model measured: the loss with the true
// partner, and with a stranger (view 2 taken from another pair of the batch).
// A decoder that rebuilds masked patches from the partner scores well below
// the stranger; one that guesses from view 1's visible patches scores the same.
struct CompletionFigures {
  int pairs = 0;
  double with_partner = 0;
  double with_stranger = 0;
};
CompletionFigures MeasureCompletion(model::Dust3rImpl& net, train::CompletionHeadImpl& head,
                                    const std::vector<CompactSegment>& segments, const std::vector<int>& gaps,
                                    int pairs_per_gap, PairOrder order, int batch, double mask_ratio,
                                    const torch::Device& device);

}  // namespace fleetcal::tools
