#include "jobs/align/pseudo_labels.h"

#include <cmath>

#include <gtest/gtest.h>

#include "jobs/align/test_scene.h"

namespace fleetcal::align {
namespace {

// Two views, both edges, 4x5 pixels; weights and confidences are set by the
// tests (the selection reads nothing else).
constexpr int kH = 4, kW = 5, kP = kH * kW;

struct Scored {
  AlignProblem problem;
  std::vector<AlignedPair> pairs;
};

Scored TwoEdges() {
  Scored s;
  s.problem.num_views = 2;
  s.problem.height = kH;
  s.problem.width = kW;
  for (auto [i, j] : {std::pair<int, int>(0, 1), std::pair<int, int>(1, 0)}) {
    PairPrediction e;
    e.i = i;
    e.j = j;
    e.pts_i.assign(3 * kP, 1.0f);
    e.pts_j.assign(3 * kP, 1.0f);
    e.conf_i.assign(kP, 1.0f);
    e.conf_j.assign(kP, 1.0f);
    s.problem.edges.push_back(e);
    AlignedPair p;
    p.i = i;
    p.j = j;
    p.weight_i.assign(kP, 0.0f);
    p.weight_j.assign(kP, 0.0f);
    s.pairs.push_back(p);
  }
  return s;
}

int Count(const std::vector<std::vector<uint8_t>>& masks) {
  int n = 0;
  for (const auto& m : masks)
    for (uint8_t v : m) n += v;
  return n;
}

// The share of all pixels selected; NaN when the selection fails.
double CoverageOf(const Scored& s, const PseudoLabelOptions& o, ConfTransform transform) {
  auto sel = SelectPseudoLabels(s.problem, s.pairs, o, transform);
  return sel.ok() ? sel->summary.coverage.all : std::nan("");
}

TEST(PseudoLabelsTest, AbsoluteCutoffKeepsWeightsStrictlyAbove) {
  Scored s = TwoEdges();
  // Pixel k of every map weighs k / 8: 1.5 itself (k = 12) is not kept.
  for (auto& p : s.pairs)
    for (int k = 0; k < kP; ++k) p.weight_i[k] = p.weight_j[k] = 0.125f * k;
  PseudoLabelOptions o;
  o.cutoff = 1.5;
  auto sel = SelectPseudoLabels(s.problem, s.pairs, o, ConfTransform::kLog);
  ASSERT_TRUE(sel.ok()) << sel.status();
  for (size_t e = 0; e < 2; ++e)
    for (int k = 0; k < kP; ++k) {
      EXPECT_EQ(sel->valid_i[e][k], s.pairs[e].weight_i[k] > 1.5f) << "edge " << e << " pixel " << k;
      EXPECT_EQ(sel->valid_j[e][k], s.pairs[e].weight_j[k] > 1.5f) << "edge " << e << " pixel " << k;
    }
  EXPECT_EQ(Count(sel->valid_i), 2 * 7);  // k = 13..19 on both edges
  EXPECT_DOUBLE_EQ(sel->summary.cutoff_view1, 1.5);
  EXPECT_DOUBLE_EQ(sel->summary.cutoff_view2, 1.5);
  EXPECT_DOUBLE_EQ(sel->summary.coverage.all, 7.0 / kP);
  EXPECT_DOUBLE_EQ(sel->summary.coverage.view1, 7.0 / kP);
}

TEST(PseudoLabelsTest, KeepFractionIsAQuantileOverTheSceneOrEachView) {
  Scored s = TwoEdges();
  // Distinct scores; every view-1 pixel outscores every view-2 pixel.
  for (int e = 0; e < 2; ++e)
    for (int k = 0; k < kP; ++k) {
      s.pairs[e].weight_i[k] = 100.0f + k + kP * e;
      s.pairs[e].weight_j[k] = 1.0f + k + kP * e;
    }
  PseudoLabelOptions o;
  o.keep_fraction = 0.25;
  auto expect = [&](KeepBy by, double cutoff1, double cutoff2, int kept1, int kept2) {
    o.keep_by = by;
    auto sel = SelectPseudoLabels(s.problem, s.pairs, o, ConfTransform::kLog);
    ASSERT_TRUE(sel.ok()) << sel.status();
    EXPECT_DOUBLE_EQ(sel->summary.cutoff_view1, cutoff1);
    EXPECT_DOUBLE_EQ(sel->summary.cutoff_view2, cutoff2);
    EXPECT_EQ(Count(sel->valid_i), kept1);
    EXPECT_EQ(Count(sel->valid_j), kept2);
    EXPECT_DOUBLE_EQ(sel->summary.coverage.view1, kept1 / 40.0);
    EXPECT_DOUBLE_EQ(sel->summary.coverage.view2, kept2 / 40.0);
    EXPECT_DOUBLE_EQ(sel->summary.coverage.all, (kept1 + kept2) / 80.0);
  };
  // One quantile over the 80 scores: the 61st smallest (index 60) is view
  // 1's 21st, 120; the 19 above it are labels, all in view 1.
  expect(KeepBy::kScene, 120.0, 120.0, 19, 0);
  // A quantile per view over its 40 scores (index 30): each view keeps 9.
  expect(KeepBy::kView, 130.0, 31.0, 9, 9);
}

TEST(PseudoLabelsTest, RawSelectsByTheTransformedConfidenceNotTheWeight) {
  Scored s = TwoEdges();
  // Even pixels: confident prediction the aligner down-weighted; odd pixels
  // the reverse.
  for (auto& e : s.problem.edges)
    for (int k = 0; k < kP; ++k) e.conf_i[k] = e.conf_j[k] = k % 2 == 0 ? std::exp(2.0f) : 1.0f;
  for (auto& p : s.pairs)
    for (int k = 0; k < kP; ++k) p.weight_i[k] = p.weight_j[k] = k % 2 == 0 ? 0.0f : 2.0f;
  PseudoLabelOptions o;
  o.cutoff = 1.5;
  auto calibrated = SelectPseudoLabels(s.problem, s.pairs, o, ConfTransform::kLog);
  o.score = PseudoLabelScore::kRaw;
  auto raw_log = SelectPseudoLabels(s.problem, s.pairs, o, ConfTransform::kLog);
  auto raw_none = SelectPseudoLabels(s.problem, s.pairs, o, ConfTransform::kNone);
  ASSERT_TRUE(calibrated.ok() && raw_log.ok() && raw_none.ok());
  for (int k = 0; k < kP; ++k) {
    EXPECT_EQ(calibrated->valid_i[0][k], k % 2 == 1) << k;
    EXPECT_EQ(raw_log->valid_i[0][k], k % 2 == 0) << k;  // log(e^2) = 2 > 1.5, log 1 = 0
    EXPECT_EQ(raw_none->valid_j[1][k], k % 2 == 0) << k;  // e^2 > 1.5 > 1
  }
  // Raw scores are the confidence without the aligner's exclusion: a
  // confidence of log 0.4 < exclude_below 0.5 still counts by its value.
  for (auto& e : s.problem.edges)
    for (int k = 0; k < kP; ++k) e.conf_i[k] = e.conf_j[k] = std::exp(0.4f);
  o.cutoff = 0.3;
  EXPECT_DOUBLE_EQ(CoverageOf(s, o, ConfTransform::kLog), 1.0);
}

TEST(PseudoLabelsTest, APixelOfWeightZeroIsNeverALabel) {
  Scored s = TwoEdges();
  // 3 of every 4 pixels excluded (weight 0); asking for half the pixels
  // puts the quantile at 0 and keeps only the weighted quarter.
  for (auto& p : s.pairs)
    for (int k = 0; k < kP; ++k) p.weight_i[k] = p.weight_j[k] = k % 4 == 0 ? 1.0f + k : 0.0f;
  PseudoLabelOptions o;
  o.keep_fraction = 0.5;
  for (KeepBy by : {KeepBy::kScene, KeepBy::kView}) {
    o.keep_by = by;
    auto sel = SelectPseudoLabels(s.problem, s.pairs, o, ConfTransform::kLog);
    ASSERT_TRUE(sel.ok()) << sel.status();
    EXPECT_DOUBLE_EQ(sel->summary.cutoff_view1, 0.0);
    for (size_t e = 0; e < 2; ++e)
      for (int k = 0; k < kP; ++k) {
        if (s.pairs[e].weight_i[k] == 0.0f) EXPECT_EQ(sel->valid_i[e][k], 0) << k;
        if (s.pairs[e].weight_j[k] == 0.0f) EXPECT_EQ(sel->valid_j[e][k], 0) << k;
      }
    EXPECT_DOUBLE_EQ(sel->summary.coverage.all, 0.25);
  }
  // Even keep_fraction 1 keeps no pixel of weight 0.
  o.keep_fraction = 1.0;
  EXPECT_DOUBLE_EQ(CoverageOf(s, o, ConfTransform::kLog), 0.25);
}

TEST(PseudoLabelsTest, MismatchedPairsOrBadOptionsAreErrors) {
  Scored s = TwoEdges();
  std::vector<AlignedPair> one(s.pairs.begin(), s.pairs.begin() + 1);
  auto r = SelectPseudoLabels(s.problem, one, PseudoLabelOptions(), ConfTransform::kLog);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  s.pairs[1].weight_j.resize(3);
  r = SelectPseudoLabels(s.problem, s.pairs, PseudoLabelOptions(), ConfTransform::kLog);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("edge 1"), std::string::npos) << r.status();
  PseudoLabelOptions bad;
  bad.keep_fraction = 1.5;
  r = SelectPseudoLabels(s.problem, TwoEdges().pairs, bad, ConfTransform::kLog);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("keep_fraction"), std::string::npos) << r.status();
}

TEST(PseudoLabelsTest, GlobalAlignReturnsThisSelection) {
  // What GlobalAlign (align_test, bench align) reports is this function's
  // selection with the options it was given.
  const auto scene = testing::MakeSyntheticScene(3, 8, 10, 0.05);
  AlignOptions options;
  options.pseudo_labels.keep_fraction = 0.2;
  options.pseudo_labels.keep_by = KeepBy::kView;
  auto r = GlobalAlign(scene.problem, options);
  ASSERT_TRUE(r.ok()) << r.status();
  auto sel = SelectPseudoLabels(scene.problem, r->pairs, options.pseudo_labels, options.conf_transform);
  ASSERT_TRUE(sel.ok()) << sel.status();
  for (size_t e = 0; e < r->pairs.size(); ++e) {
    EXPECT_EQ(r->pairs[e].valid_i, sel->valid_i[e]) << "edge " << e;
    EXPECT_EQ(r->pairs[e].valid_j, sel->valid_j[e]) << "edge " << e;
  }
  EXPECT_DOUBLE_EQ(r->pseudo_labels.cutoff_view2, sel->summary.cutoff_view2);
  EXPECT_DOUBLE_EQ(r->pseudo_labels.coverage.view1, sel->summary.coverage.view1);
  EXPECT_NEAR(r->pseudo_labels.coverage.view1, 0.2, 0.02);
  EXPECT_NEAR(r->pseudo_labels.coverage.view2, 0.2, 0.02);
}

}  // namespace
}  // namespace fleetcal::align
