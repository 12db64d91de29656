// Pre-processing as the official dust3r.utils.image.load_images, and batched
// pair inference as dust3r.inference.inference.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <torch/torch.h>

#include "common/status.h"
#include "jobs/model/dust3r.h"

namespace fleetcal::model {

struct PreprocessOptions {
  int size = 512;          // long side after resizing (224: short side, square crop)
  bool resize = true;      // false: keep the resolution, only crop to the patch grid
  bool square_ok = false;  // official: a square image is cropped to 4:3 unless square_ok
  int patch_size = 16;
  Status Check() const;
};

// BGR (or grey / BGRA) 8-bit image -> [3, H, W] float RGB in [-1, 1], H and W
// multiples of the patch size. The official loader resizes with PIL (LANCZOS
// when shrinking, BICUBIC when enlarging); OpenCV has no PIL-identical filter,
// so shrinking uses INTER_AREA (anti-aliased like PIL's LANCZOS) and enlarging
// INTER_CUBIC. The crop is the official one: centred, (2 * (W/2) / 16) * 16 wide.
StatusOr<torch::Tensor> PreprocessImage(const cv::Mat& image, const PreprocessOptions& options);
// Reads `path` (cv::imread, checked) and pre-processes it.
StatusOr<torch::Tensor> LoadImageForModel(const std::string& path,
                                          const PreprocessOptions& options);
// The uint8 HxWx3 RGB -> [-1, 1] normalisation alone (ImgNorm).
torch::Tensor NormalizeRgb(const torch::Tensor& rgb_u8);

struct InferenceOptions {
  std::string device = "cpu";  // "cpu", "cuda", "cuda:N"
  int batch_size = 8;          // image pairs per forward pass
  int threads = 0;             // torch intra-op threads; 0 leaves the setting alone
  Status Check() const;
};

// One prediction of an ordered pair (i, j), on the CPU.
struct PairPrediction {
  int i = 0, j = 0;
  torch::Tensor pts3d_i;  // [H, W, 3] view i in view i's frame
  torch::Tensor conf_i;   // [H, W]
  torch::Tensor pts3d_j;  // [H, W, 3] view j in view i's frame
  torch::Tensor conf_j;   // [H, W]
};

// Runs the model on the ordered pairs of `images` ([3, H, W] each, on any
// device). Pairs are batched `batch_size` at a time in the given order (list
// (i, j) next to (j, i) to get both directions of a pair in one batch, as
// SymmetricPairs does: such a batch encodes each image once, as the official
// symmetrized forward); pairs of different shapes run one at a time, as the
// official inference does. No gradients; `model` must already be on the device.
StatusOr<std::vector<PairPrediction>> InferPairs(Dust3rImpl& model,
                                                 const std::vector<torch::Tensor>& images,
                                                 const std::vector<std::pair<int, int>>& pairs,
                                                 const InferenceOptions& options);

// All ordered pairs of n images, (i, j) followed by (j, i): the complete graph.
std::vector<std::pair<int, int>> SymmetricPairs(int n);

}  // namespace fleetcal::model
