// CroCo's cross-view completion on the tiny reference model (config A, 64x64,
// 16 patches): what the masking hides, that training on it teaches the
// decoder to take a masked patch from the partner image, and that the joint
// 3D + completion step is the sum of the two objectives' steps.
#include "jobs/train/croco.h"

#include <gtest/gtest.h>

#include <limits>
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

// Points in front of the camera (z in [2, 3]) and every pixel labelled: a 3D
// target the loss can score.
PairTargets RandomTargets(int64_t batch, uint64_t seed) {
  torch::manual_seed(seed);
  auto points = [&] { return torch::rand({batch, 64, 64, 3}) + torch::tensor({0.0f, 0.0f, 2.0f}); };
  auto all = torch::ones({batch, 64, 64}, torch::kBool);
  return {points(), points(), all, all};
}

// The change of every parameter of `net` and `head` an optimizer step made
// from the weights in `before`.
std::vector<torch::Tensor> Moves(model::Dust3rImpl& net, CompletionHeadImpl& head,
                                 const std::vector<torch::Tensor>& before) {
  std::vector<torch::Tensor> now = net.UniqueParameters(), out;
  for (const auto& p : head.parameters()) now.push_back(p);
  for (size_t k = 0; k < now.size(); ++k) out.push_back(now[k].detach() - before[k]);
  return out;
}

TEST(CrocoTest, JointStepIsTheThreeDStepPlusTheWeightedCompletionStep) {
  // Under plain SGD (no clipping, no momentum) a step moves the weights by
  // -lr times the gradient, so the joint step's move must be the 3D step's
  // plus the weight times the completion step's, each from the same start.
  const double weight = 0.25, lr = 0.05;
  auto img1 = Images(2, 11), img2 = Images(2, 12);
  const PairTargets target = RandomTargets(2, 13);
  std::mt19937_64 rng(4);
  const torch::Tensor visible = SampleVisiblePatches(2, 16, 0.75, rng);
  struct Copy {
    std::shared_ptr<model::Dust3rImpl> net = TinyModel();
    CompletionHead head{nullptr};
    std::vector<torch::Tensor> params, before;
    std::unique_ptr<torch::optim::SGD> opt;
    explicit Copy(bool with_head) {
      torch::manual_seed(21);  // the same fresh head in every copy
      head = CompletionHead(net->config().dec_embed_dim, net->config().patch_size);
      params = net->UniqueParameters();
      if (with_head)
        for (const auto& p : head->parameters()) params.push_back(p);
      for (const auto& p : net->UniqueParameters()) before.push_back(p.detach().clone());
      for (const auto& p : head->parameters()) before.push_back(p.detach().clone());
    }
  };
  Copy regression(false), completion(true), joint(true);
  for (Copy* c : {&regression, &completion, &joint})
    c->opt = std::make_unique<torch::optim::SGD>(c->params, torch::optim::SGDOptions(lr));

  FinetuneOptions fo;
  fo.grad_clip = 0;
  StatusOr<double> l3d = TrainStep(*regression.net, *regression.opt, img1, img2, target, fo, regression.params);
  StatusOr<double> lc = CompletionStep(*completion.net, *completion.head, *completion.opt, img1, img2, visible,
                                       completion.params, 0);
  JointOptions jo;
  jo.loss = fo.loss;
  jo.completion_weight = weight;
  StatusOr<JointLoss> lj = JointStep(*joint.net, *joint.head, *joint.opt, img1, img2, target, visible, jo, joint.params);
  ASSERT_TRUE(l3d.ok() && lc.ok() && lj.ok());
  EXPECT_NEAR(lj->regression, *l3d, 1e-6 * std::abs(*l3d));
  EXPECT_NEAR(lj->completion, *lc, 1e-6 * std::abs(*lc));
  EXPECT_NEAR(lj->total, *l3d + weight * *lc, 1e-5 * std::abs(lj->total));

  auto m3d = Moves(*regression.net, *regression.head, regression.before);
  auto mc = Moves(*completion.net, *completion.head, completion.before);
  auto mj = Moves(*joint.net, *joint.head, joint.before);
  double largest = 0, worst = 0, completion_part = 0;
  for (size_t k = 0; k < mj.size(); ++k) {
    largest = std::max(largest, mj[k].abs().max().item<double>());
    worst = std::max(worst, (mj[k] - m3d[k] - weight * mc[k]).abs().max().item<double>());
    completion_part = std::max(completion_part, (weight * mc[k]).abs().max().item<double>());
  }
  ASSERT_GT(largest, 0.0) << "the joint step moved nothing";
  ASSERT_GT(completion_part, 1e-3 * largest) << "the completion step adds too little to tell";
  EXPECT_LT(worst, 1e-3 * largest) << "joint move differs from 3D + " << weight << " x completion by " << worst;

  // A non-finite 3D target diverges and is refused, naming the objective.
  PairTargets bad = target;
  bad.pts1 = bad.pts1 * std::numeric_limits<float>::quiet_NaN();
  StatusOr<JointLoss> diverged = JointStep(*joint.net, *joint.head, *joint.opt, img1, img2, bad, visible, jo, joint.params);
  ASSERT_FALSE(diverged.ok());
  EXPECT_NE(diverged.status().message().find("3d+croco training diverged"), std::string::npos)
      << diverged.status().ToString();
}

}  // namespace
}  // namespace fleetcal::train
