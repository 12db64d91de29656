// The confidence-aware loss and the fine-tuning loop on a tiny model (the
// reference config A) with ground-truth point maps of a synthetic scene.
#include <gtest/gtest.h>

#include "common/safetensors.h"
#include "jobs/model/lora.h"
#include "jobs/model/tensor_io.h"
#include "jobs/train/finetune.h"
#include "jobs/train/loss.h"

namespace fleetcal::train {
namespace {

const std::string kRef = "../shared/reference/dust3r/";

std::shared_ptr<model::Dust3rImpl> TinyModel() {
  auto c = model::Dust3rConfig::FromJsonFile(kRef + "A_config.json");
  EXPECT_TRUE(c.ok());
  auto m = std::make_shared<model::Dust3rImpl>(*c);
  EXPECT_TRUE(model::LoadCheckpoint(*m, kRef + "A_weights.safetensors").ok());
  return m;
}

// Points of a slanted plane seen by a camera at `center` (looking down +z,
// focal 50 px, principal point at the image centre), in the world = view 1 frame.
torch::Tensor PlanePoints(int64_t h, int64_t w, double cx_world) {
  auto v = torch::arange(h, torch::kFloat).view({h, 1}).expand({h, w});
  auto u = torch::arange(w, torch::kFloat).view({1, w}).expand({h, w});
  const double f = 50.0;
  auto dx = (u - w / 2.0) / f, dy = (v - h / 2.0) / f;
  // Plane z = 3 + 0.5 y; ray from (cx, 0, 0): (cx + t dx, t dy, t).
  auto t = 3.0 / (1.0 - 0.5 * dy);
  return torch::stack({cx_world + t * dx, t * dy, t}, -1);  // [H, W, 3]
}

PairSample GroundTruthSample(bool sparse) {
  auto io = SafetensorsFile::Open(kRef + "A_io.safetensors");
  EXPECT_TRUE(io.ok());
  PairSample s;
  s.img1 = (*model::ReadTensor(**io, "img1"))[0];
  s.img2 = (*model::ReadTensor(**io, "img2"))[0];
  s.pts1 = PlanePoints(48, 64, 0.0);
  s.pts2 = PlanePoints(48, 64, 0.4);  // view 2 moved 0.4 to the right, in view 1's frame
  s.mask1 = torch::ones({48, 64}, torch::kBool);
  s.mask2 = torch::ones({48, 64}, torch::kBool);
  if (sparse) {  // pseudo-labels: about half of the pixels
    torch::manual_seed(1);
    s.mask1 = torch::rand({48, 64}) < 0.5;
    s.mask2 = torch::rand({48, 64}) < 0.5;
  }
  return s;
}

model::Dust3rOutput Predict(model::Dust3rImpl& m, const PairSample& s) {
  torch::NoGradGuard no_grad;
  m.eval();
  return m.forward(s.img1.unsqueeze(0), s.img2.unsqueeze(0));
}

PairTargets Targets(const PairSample& s) {
  return {s.pts1.unsqueeze(0), s.pts2.unsqueeze(0), s.mask1.unsqueeze(0), s.mask2.unsqueeze(0)};
}

TEST(ConfLossTest, ScaleInvariantAndMasked) {
  auto s = GroundTruthSample(true);
  auto t = Targets(s);
  model::Dust3rOutput pred;
  // A prediction that is the target up to scale has zero regression error: the
  // loss is then -alpha * log C on every valid pixel (Eq. 13).
  pred.pts3d1 = t.pts1 * 3.0;
  pred.pts3d2 = t.pts2 * 3.0;
  pred.conf1 = torch::full({1, 48, 64}, 2.0);
  pred.conf2 = torch::full({1, 48, 64}, 2.0);
  // Garbage where there is no label must not matter.
  pred.pts3d1 = torch::where(t.mask1.unsqueeze(-1), pred.pts3d1, torch::full_like(pred.pts3d1, 1e3));
  LossValue v = ConfidenceAwareLoss(pred, t);
  EXPECT_NEAR(v.total.item<double>(), 2 * (-0.2 * std::log(2.0)), 1e-5);
  EXPECT_EQ(v.valid1, t.mask1.sum().item<int64_t>());
  EXPECT_NEAR(RegressionError(pred, t), 0.0, 1e-5);

  // A shifted prediction: the loss grows with the confidence-weighted error.
  pred.pts3d2 = t.pts2 * 3.0 + 0.5;
  LossValue w = ConfidenceAwareLoss(pred, t);
  EXPECT_GT(w.view2, v.view2 + 0.01);
  // (view 1's term changes too: the normalisation of Eq. 12 is joint.)
  // Eq. 13 by hand for view 2 with C = 2.
  auto dn = [&](const torch::Tensor& a, const torch::Tensor& b) {
    auto d = (a.norm(2, -1) * t.mask1).sum() + (b.norm(2, -1) * t.mask2).sum();
    return d / (t.mask1.sum() + t.mask2.sum());
  };
  auto zp = dn(pred.pts3d1, pred.pts3d2), zg = dn(t.pts1, t.pts2);
  auto l2 = (pred.pts3d2 / zp - t.pts2 / zg).norm(2, -1).masked_select(t.mask2);
  EXPECT_NEAR(w.view2, (2.0 * l2 - 0.2 * std::log(2.0)).mean().item<double>(), 1e-4);

  // No valid pixels: zero, no gradient, no NaN.
  t.mask1.zero_();
  t.mask2.zero_();
  LossValue z = ConfidenceAwareLoss(pred, t);
  EXPECT_EQ(z.total.item<double>(), 0.0);
}

TEST(FinetuneTest, CosineScheduleWithoutWarmup) {
  FinetuneOptions o;
  EXPECT_DOUBLE_EQ(CosineLr(o, 0, 50), 1e-3);
  EXPECT_NEAR(CosineLr(o, 49, 50), 1e-5, 1e-12);
  for (int s = 1; s < 50; ++s) EXPECT_LT(CosineLr(o, s, 50), CosineLr(o, s - 1, 50));
  EXPECT_TRUE(o.Check().ok());
  o.epochs = 0;
  EXPECT_FALSE(o.Check().ok());
}

// Ground truth the architecture can express: the point maps of the same base
// model with a hidden random rank-16 adapter (a "teacher"). A fresh adapter
// (B = 0) trained on them, on sparse labels, must remove >= 90 % of the error.
PairSample TeacherSample() {
  auto teacher = TinyModel();
  model::LoraOptions lora;
  lora.seed = 7;
  EXPECT_TRUE(model::ApplyLora(*teacher, lora).ok());
  {
    torch::NoGradGuard no_grad;
    torch::manual_seed(11);
    for (auto& [name, t] : model::LoraParameters(*teacher)) {
      if (name.find("lora_B") != std::string::npos) t.normal_(0.0, 0.05);
    }
  }
  PairSample s = GroundTruthSample(/*sparse=*/true);
  auto out = Predict(*teacher, s);
  s.pts1 = out.pts3d1[0];
  s.pts2 = out.pts3d2[0];
  return s;
}

TEST(FinetuneTest, LoraFitsGroundTruthAndKeepsBaseFrozen) {
  torch::set_num_threads(1);
  auto m = TinyModel();
  auto sample = TeacherSample();
  const double err0 = RegressionError(Predict(*m, sample), Targets(sample));
  ASSERT_GT(err0, 0.01);
  std::map<std::string, torch::Tensor> base;
  for (const auto& kv : m->named_parameters()) base[kv.key()] = kv.value().clone();

  ASSERT_TRUE(model::ApplyLora(*m, model::LoraOptions{}).ok());
  FinetuneOptions o;
  o.epochs = 80;  // one pair: more epochs than the paper's 10 over 90 pairs
  o.batch_size = 1;
  o.lr = 5e-3;
  o.weight_decay = 0.0;
  std::vector<double> fractions;
  auto r = Finetune(*m, {sample}, o, [&](const std::string& stage, double f) {
    EXPECT_EQ(stage, "finetune");
    fractions.push_back(f);
  });
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->steps, 80);
  ASSERT_EQ(fractions.size(), 80u);
  EXPECT_DOUBLE_EQ(fractions.back(), 1.0);
  EXPECT_LT(r->epoch_loss.back(), r->first_loss);

  auto unmerged = Predict(*m, sample);
  const double err1 = RegressionError(unmerged, Targets(sample));
  std::cout << "[finetune] regression error " << err0 << " -> " << err1 << " ("
            << 100.0 * (1.0 - err1 / err0) << " % lower), conf loss " << r->first_loss
            << " -> " << r->epoch_loss.back() << "\n";
  EXPECT_LT(err1, 0.1 * err0);  // at least 90 % lower

  // Only LoRA parameters changed: the base weights are bit-identical.
  for (const auto& kv : m->named_parameters()) {
    EXPECT_TRUE(torch::equal(kv.value(), base[kv.key()])) << kv.key();
  }
  // Merged and unmerged agree.
  model::MergeLora(*m);
  auto merged = Predict(*m, sample);
  EXPECT_LT((merged.pts3d1 - unmerged.pts3d1).abs().max().item<double>(), 1e-5);
  EXPECT_LT((merged.pts3d2 - unmerged.pts3d2).abs().max().item<double>(), 1e-5);
  EXPECT_LT((merged.conf1 - unmerged.conf1).abs().max().item<double>(), 1e-5);
  EXPECT_LT((merged.conf2 - unmerged.conf2).abs().max().item<double>(), 1e-5);
}

TEST(FinetuneTest, FullFinetuneTrainsBaseWeights) {
  torch::set_num_threads(1);
  auto m = TinyModel();
  auto sample = GroundTruthSample(false);
  auto before = m->named_parameters()["enc_blocks.0.attn.qkv.weight"].clone();
  FinetuneOptions o;
  o.epochs = 3;
  o.trainable = Trainable::kAll;
  auto r = Finetune(*m, {sample, sample}, o);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->steps, 3);
  EXPECT_FALSE(torch::equal(before, m->named_parameters()["enc_blocks.0.attn.qkv.weight"]));
}

TEST(FinetuneTest, CancelAndBadInput) {
  auto m = TinyModel();
  auto sample = GroundTruthSample(false);
  FinetuneOptions o;
  // LoRA training without adapters has nothing to train.
  EXPECT_EQ(Finetune(*m, {sample}, o).status().code(), StatusCode::kFailedPrecondition);
  ASSERT_TRUE(model::ApplyLora(*m, model::LoraOptions{}).ok());
  int calls = 0;
  auto r = Finetune(*m, {sample}, o, {}, [&] { return ++calls > 2; });
  EXPECT_EQ(r.status().code(), StatusCode::kCancelled);
  EXPECT_FALSE(Finetune(*m, {}, o).ok());
  PairSample bad = sample;
  bad.pts1 = torch::zeros({10, 10, 3});
  EXPECT_EQ(Finetune(*m, {bad}, o).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace fleetcal::train
