// CroCo's cross-view completion on the tiny reference model (config A, 64x64,
// 16 patches): what the masking hides, and that training on it teaches the
// decoder to take a masked patch from the partner image.
#include "jobs/train/croco.h"

#include <gtest/gtest.h>

#include <set>

#include "jobs/train/test_model.h"

namespace fleetcal::train {
namespace {

std::shared_ptr<model::Dust3rImpl> TinyModel() {
  auto m = testing::ReferenceModelA();
  m->eval();
  return m;
}

// Smooth random images in [-1, 1]: every 16-px patch has its own content.
torch::Tensor Images(int64_t batch, uint64_t seed) {
  torch::manual_seed(seed);
  auto coarse = torch::rand({batch, 3, 8, 8}) * 2 - 1;
  return torch::nn::functional::interpolate(
      coarse, torch::nn::functional::InterpolateFuncOptions().size(std::vector<int64_t>{64, 64}).mode(torch::kBilinear).align_corners(false));
}

TEST(CrocoTest, PatchifyIsRowMajorOverPatchesAndKeepsEveryPixel) {
  auto img = torch::zeros({1, 3, 64, 64});
  for (int py = 0; py < 4; ++py)
    for (int px = 0; px < 4; ++px)
      img.index_put_({0, torch::indexing::Slice(), torch::indexing::Slice(py * 16, py * 16 + 16),
                      torch::indexing::Slice(px * 16, px * 16 + 16)},
                     float(py * 4 + px));
  auto rows = Patchify(img, 16);
  ASSERT_EQ(rows.sizes(), (std::vector<int64_t>{1, 16, 16 * 16 * 3}));
  for (int k = 0; k < 16; ++k) {
    EXPECT_EQ(rows[0][k].min().item<float>(), float(k));
    EXPECT_EQ(rows[0][k].max().item<float>(), float(k));
  }
  auto noise = torch::randn({2, 3, 64, 64});
  EXPECT_NEAR(Patchify(noise, 16).pow(2).sum().item<double>(), noise.pow(2).sum().item<double>(), 1e-2);
}

TEST(CrocoTest, VisiblePatchesAreDistinctSortedAndSeeded) {
  std::mt19937_64 a(5), b(5), c(6);
  auto va = SampleVisiblePatches(8, 48, 0.9, a), vb = SampleVisiblePatches(8, 48, 0.9, b);
  auto vc = SampleVisiblePatches(8, 48, 0.9, c);
  ASSERT_EQ(va.sizes(), (std::vector<int64_t>{8, 5}));  // round(48 * 0.1)
  EXPECT_TRUE(torch::equal(va, vb));
  EXPECT_FALSE(torch::equal(va, vc));
  for (int s = 0; s < 8; ++s) {
    std::set<int64_t> seen;
    for (int k = 0; k < 5; ++k) {
      const int64_t i = va[s][k].item<int64_t>();
      EXPECT_GE(i, 0);
      EXPECT_LT(i, 48);
      if (k > 0) EXPECT_GT(i, va[s][k - 1].item<int64_t>());
      seen.insert(i);
    }
    EXPECT_EQ(seen.size(), 5u);
  }
  std::mt19937_64 d(1);
  EXPECT_EQ(SampleVisiblePatches(1, 16, 0.99, d).size(1), 1);  // never nothing visible
}

TEST(CrocoTest, AMaskedPatchReachesTheDecoderOnlyThroughTheOtherView) {
  torch::NoGradGuard no_grad;
  auto net = TinyModel();
  auto img1 = Images(1, 1), img2 = Images(1, 2);
  auto visible = torch::tensor({{0, 5, 10}}, torch::kLong);
  auto base = net->CompleteView1(img1, img2, visible);
  ASSERT_EQ(base.sizes(), (std::vector<int64_t>{1, 16, 64}));
  auto patch = [](torch::Tensor img, int k) {  // patch k of a 4x4 grid, brightened
    img = img.clone();
    auto s = img.index({0, torch::indexing::Slice(), torch::indexing::Slice(k / 4 * 16, k / 4 * 16 + 16),
                        torch::indexing::Slice(k % 4 * 16, k % 4 * 16 + 16)});
    s.add_(0.5);
    return img;
  };
  EXPECT_EQ((net->CompleteView1(patch(img1, 3), img2, visible) - base).abs().max().item<float>(), 0.0f)
      << "a masked patch of view 1 leaked into the decoder";
  EXPECT_GT((net->CompleteView1(patch(img1, 5), img2, visible) - base).abs().max().item<float>(), 1e-4f);
  EXPECT_GT((net->CompleteView1(img1, patch(img2, 3), visible) - base).abs().max().item<float>(), 1e-4f);
}

TEST(CrocoTest, TrainingTeachesTheDecoderToTakeMaskedPatchesFromThePartner) {
  auto net = TinyModel();
  CompletionHead head(net->config().dec_embed_dim, net->config().patch_size);
  std::vector<torch::Tensor> params = net->UniqueParameters();
  for (const auto& p : head->parameters()) params.push_back(p);
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-3).weight_decay(0));
  std::mt19937_64 rng(3);
  // The partner holds view 1 itself: every masked patch is there to be found.
  for (int step = 0; step < 150; ++step) {
    auto img = Images(4, 100 + step);
    auto visible = SampleVisiblePatches(4, 16, 0.75, rng);
    ASSERT_TRUE(CompletionStep(*net, *head, opt, img, img, visible, params, 1.0).ok());
  }
  torch::NoGradGuard no_grad;
  net->eval();
  auto img = Images(8, 7), other = Images(8, 8);
  auto visible = SampleVisiblePatches(8, 16, 0.75, rng);
  const double with_partner = CompletionLoss(*net, *head, img, img, visible).item<double>();
  const double with_stranger = CompletionLoss(*net, *head, img, other, visible).item<double>();
  EXPECT_LT(with_partner, 0.7 * with_stranger) << with_partner << " vs " << with_stranger;
}

}  // namespace
}  // namespace fleetcal::train
