#include "jobs/handlers/label_quality.h"

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

namespace fleetcal::jobs {
namespace {

// Two views of a tilted plane, camera 2 one metre to the right of camera 1:
// the ground truth a calibrate job would load.
ViewSet TwoViewsOfAPlane(int w, int h) {
  ViewSet v;
  v.width = w;
  v.height = h;
  for (int k = 0; k < 2; ++k) {
    cv::Mat depth(h, w, CV_32F);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) depth.at<float>(y, x) = 8.0f + 0.1f * x + 0.05f * y + k;
    depth.at<float>(0, 0) = 0;  // one pixel without ground truth (sky)
    v.gt_depth.push_back(depth);
    v.gt_focal.push_back(10.0);
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    T(0, 3) = k;
    v.gt_world_from_cam.push_back(T);
  }
  return v;
}

struct Fixture {
  ViewSet views = TwoViewsOfAPlane(8, 6);
  align::AlignProblem problem;
  align::AlignResult aligned;
  std::vector<std::vector<uint8_t>> selected_i, selected_j;
  Fixture() {
    std::vector<float> gi, gj;
    std::vector<uint8_t> vi, vj;
    GtPointsInCam(views, 0, 0, &gi, &vi);
    GtPointsInCam(views, 0, 1, &gj, &vj);
    align::PairPrediction pred;
    pred.i = 0;
    pred.j = 1;
    pred.pts_i = gi;
    pred.pts_j = gj;
    align::AlignedPair pair;
    pair.label_i = gi;
    pair.label_j = gj;
    problem.num_views = 2;
    problem.height = views.height;
    problem.width = views.width;
    problem.edges.push_back(pred);
    aligned.pairs.push_back(pair);
    const size_t hw = static_cast<size_t>(views.height) * views.width;
    selected_i.assign(1, std::vector<uint8_t>(hw, 1));
    selected_j.assign(1, std::vector<uint8_t>(hw, 0));
  }
};

TEST(LabelQualityTest, IsScaleFreeAndZeroForTheTruth) {
  Fixture f;
  // Predictions at another scale (DUSt3R's are up to scale) lose nothing.
  for (float& x : f.problem.edges[0].pts_i) x *= 3.0f;
  for (float& x : f.problem.edges[0].pts_j) x *= 3.0f;
  const LabelQuality q = MeasureLabelQuality(f.views, f.problem, f.aligned, f.selected_i, f.selected_j);
  EXPECT_NEAR(q.label_error[0][0], 0.0, 1e-6);
  EXPECT_NEAR(q.label_error[1][0], 0.0, 1e-6);
  EXPECT_NEAR(q.prediction_error[0][0], 0.0, 1e-6);
  EXPECT_NEAR(q.prediction_error[1][0], 0.0, 1e-6);
  // No view-2 pixel selected: nothing to measure there.
  EXPECT_TRUE(std::isnan(q.label_error[1][1]));
  EXPECT_NEAR(q.label_error[0][1], 0.0, 1e-6);
}

TEST(LabelQualityTest, AMotionBlindViewTwoCountsOnlyInViewTwoAndOnlyWhereSelected) {
  Fixture f;
  // The prediction of view 2 ignores the camera's motion: view 2's points
  // where view 1's are (the motion-blind guess); the labels keep the truth.
  f.problem.edges[0].pts_j = f.problem.edges[0].pts_i;
  const size_t hw = f.selected_j[0].size();
  for (size_t k = 0; k < hw / 2; ++k) f.selected_j[0][k] = 1;
  const LabelQuality q = MeasureLabelQuality(f.views, f.problem, f.aligned, f.selected_i, f.selected_j);
  EXPECT_NEAR(q.label_error[1][0], 0.0, 1e-6);
  EXPECT_GT(q.prediction_error[1][0], 0.05);
  EXPECT_GT(q.prediction_error[1][1], 0.05);
  // View 1's prediction is the truth up to the normalization the wrong view 2
  // moves: small against view 2's error.
  EXPECT_LT(q.prediction_error[0][0], 0.5 * q.prediction_error[1][0]);
  // The label, not the prediction, is what is wrong: swap them and the
  // figures swap.
  std::swap(f.problem.edges[0].pts_j, f.aligned.pairs[0].label_j);
  std::swap(f.problem.edges[0].pts_i, f.aligned.pairs[0].label_i);
  const LabelQuality s = MeasureLabelQuality(f.views, f.problem, f.aligned, f.selected_i, f.selected_j);
  EXPECT_NEAR(s.label_error[1][0], q.prediction_error[1][0], 1e-9);
  EXPECT_NEAR(s.prediction_error[1][1], q.label_error[1][1], 1e-9);
}

}  // namespace
}  // namespace fleetcal::jobs
