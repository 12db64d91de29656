// The confidence-aware loss and the fine-tuning loop on a tiny model (the
// reference config A) with ground-truth point maps of a synthetic scene.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include "common/safetensors.h"
#include "jobs/data/synth.h"
#include "jobs/model/inference.h"
#include "jobs/model/lora.h"
#include "jobs/model/tensor_io.h"
#include "jobs/train/finetune.h"
#include "jobs/train/loss.h"
#include "jobs/train/test_model.h"
#include "tests/testdata.h"

namespace fleetcal::train {
namespace {

const std::string kRef = testdata::Dust3rReferenceDir();

std::shared_ptr<model::Dust3rImpl> TinyModel() { return testing::ReferenceModelA(); }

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

// Ground truth of a synthetic street (jobs/data synth, rendered in memory at
// config A's 64x48): frames `a` and `b` of one segment, with targets as DUSt3R
// training (and `fleetcal pretrain`) builds them: view 1's points in view 1's
// camera frame, view 2's points moved into view 1's frame by the GT poses,
// valid where the GT depth is > 0 (the sky has none).
PairSample SynthGroundTruthSample(uint64_t scene_seed, int a, int b) {
  data::SynthOptions so;
  so.width = 64;
  so.height = 48;
  so.frames = std::max(a, b) + 1;
  so.moving_cars = 0;
  auto scene = data::SynthScene::Generate(scene_seed, so);
  const data::Intrinsics k = scene->intrinsics();
  const data::SynthFrame fa = scene->Render(a), fb = scene->Render(b);
  auto image = [](const cv::Mat& rgb) {  // [H, W, 3] uint8 RGB -> [3, H, W] in [-1, 1]
    return model::NormalizeRgb(
        torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8).clone());
  };
  // The points of `f` in the frame of `to` ([H, W, 3]) and their validity ([H, W]).
  auto points = [&](const data::SynthFrame& f, const Eigen::Matrix4d& to_from_cam,
                    torch::Tensor* pts, torch::Tensor* mask) {
    *pts = torch::zeros({so.height, so.width, 3});
    *mask = torch::zeros({so.height, so.width}, torch::kBool);
    auto pa = pts->accessor<float, 3>();
    auto ma = mask->accessor<bool, 2>();
    for (int v = 0; v < so.height; ++v)
      for (int u = 0; u < so.width; ++u) {
        const double z = f.depth.at<float>(v, u);
        if (!(z > 0)) continue;
        // The ray through pixel (u, v) is K^-1 (u, v, 1) (synth.h).
        Eigen::Vector3d p((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        p = to_from_cam.topLeftCorner<3, 3>() * p + to_from_cam.topRightCorner<3, 1>();
        for (int c = 0; c < 3; ++c) pa[v][u][c] = static_cast<float>(p[c]);
        ma[v][u] = true;
      }
  };
  PairSample s;
  s.img1 = image(fa.rgb);
  s.img2 = image(fb.rgb);
  points(fa, Eigen::Matrix4d::Identity(), &s.pts1, &s.mask1);
  points(fb, fa.world_from_cam.inverse() * fb.world_from_cam, &s.pts2, &s.mask2);
  return s;
}

TEST(FinetuneTest, SynthGroundTruthTargetsAreConsistent) {
  // The same street point seen from both views lands at one place in view 1's
  // frame: view 2's points of a pair (a, a) equal view 1's.
  PairSample same = SynthGroundTruthSample(3, 2, 2);
  EXPECT_TRUE(torch::equal(same.mask1, same.mask2));
  EXPECT_LT((same.pts1 - same.pts2).abs().max().item<double>(), 1e-4);
  PairSample s = SynthGroundTruthSample(3, 0, 4);
  const double valid = s.mask1.to(torch::kFloat).mean().item<double>();
  EXPECT_GT(valid, 0.3);  // road, facades, cars
  EXPECT_LT(valid, 1.0);  // and sky without depth
  // The camera drives forward (+z): the moved view's points are farther ahead
  // in view 1's frame than in its own.
  EXPECT_GT(s.pts2.select(-1, 2).masked_select(s.mask2).mean().item<double>(),
            s.pts1.select(-1, 2).masked_select(s.mask1).mean().item<double>());
}

// Fine-tuning a tiny model with LoRA on a pair's ground-truth point
// maps lowers the loss by at least 90 %.
//
// Config A's head is linear and random: each 16x16 patch's 1024 outputs are
// one fixed matrix times the patch's 64-dim decoder token, so adapters on the
// attention linears alone (the paper's targets) cannot shape a street's point
// map: measured, 80 to 300 steps at lr 5e-3 to 5e-2 lower the regression
// error by 9-14 % only (adapters on the MLPs as well: 14 %), where full
// fine-tuning lowers it by 93 % in 200 steps. With the head's two projections
// among the targets (rank 16 like the rest) the adapters reach 93 %.
TEST(FinetuneTest, LoraFitsGroundTruthAndKeepsBaseFrozen) {
  torch::set_num_threads(1);
  auto m = TinyModel();
  auto sample = SynthGroundTruthSample(3, 0, 4);
  const double err0 = RegressionError(Predict(*m, sample), Targets(sample));
  const double loss0 = ConfidenceAwareLoss(Predict(*m, sample), Targets(sample)).total.item<double>();
  ASSERT_GT(err0, 0.01);
  std::map<std::string, torch::Tensor> base;
  for (const auto& kv : m->named_parameters()) base[kv.key()] = kv.value().clone();

  model::LoraOptions lora;
  lora.targets.push_back("downstream_head1.proj");
  lora.targets.push_back("downstream_head2.proj");
  auto wrapped = model::ApplyLora(*m, lora);
  ASSERT_TRUE(wrapped.ok()) << wrapped.status();
  EXPECT_EQ(*wrapped, 2 * 2 + 2 * 2 * 6 + 2);
  const int steps = 300;
  FinetuneOptions o;
  o.epochs = steps;  // one pair: many more epochs than the paper's 10 over 90 pairs
  o.batch_size = 1;
  o.lr = 5e-3;
  o.weight_decay = 0.0;
  std::vector<double> fractions;
  auto r = Finetune(*m, {sample}, o, [&](const std::string& stage, double f) {
    EXPECT_EQ(stage, "finetune");
    fractions.push_back(f);
  });
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->steps, steps);
  ASSERT_EQ(fractions.size(), size_t(steps));
  EXPECT_DOUBLE_EQ(fractions.back(), 1.0);

  auto unmerged = Predict(*m, sample);
  const double err1 = RegressionError(unmerged, Targets(sample));
  const double loss1 = ConfidenceAwareLoss(unmerged, Targets(sample)).total.item<double>();
  std::cout << "[finetune] regression error " << err0 << " -> " << err1 << " ("
            << 100.0 * (1.0 - err1 / err0) << " % lower), conf loss " << loss0 << " -> " << loss1
            << "\n";
  EXPECT_NEAR(r->first_loss, loss0, 1e-5 * std::fabs(loss0));  // B = 0: the base model's loss
  // The loss (Eq. 13) has no floor at 0: C * l - alpha log C goes below zero
  // as confidences grow on well-fitted pixels, so a 90 % drop of it alone
  // could be bought with confidence. Both the loss and its regression part
  // (Eq. 11, no confidence) must fall by at least 90 %.
  EXPECT_LT(loss1, 0.1 * loss0);
  EXPECT_LT(err1, 0.1 * err0);

  // Only LoRA parameters changed: the base weights are bit-identical.
  for (const auto& kv : m->named_parameters()) {
    EXPECT_TRUE(torch::equal(kv.value(), base[kv.key()])) << kv.key();
  }
  // Merged and unmerged agree to 1e-5 of the outputs' size: the fitted points
  // reach ~500 (the loss is scale-free), where a float32 ulp is already 6e-5.
  model::MergeLora(*m);
  auto merged = Predict(*m, sample);
  auto agree = [](const torch::Tensor& a, const torch::Tensor& b) {
    return (a - b).abs().max().item<double>() / b.abs().max().item<double>();
  };
  EXPECT_LT(agree(merged.pts3d1, unmerged.pts3d1), 1e-5);
  EXPECT_LT(agree(merged.pts3d2, unmerged.pts3d2), 1e-5);
  EXPECT_LT(agree(merged.conf1, unmerged.conf1), 1e-5);
  EXPECT_LT(agree(merged.conf2, unmerged.conf2), 1e-5);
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
