#include "jobs/data/tum.h"

#include <cstdio>
#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "jobs/data/test_util.h"

namespace fleetcal::data {
namespace {
using testing::TempDir;

std::string Ts(double t) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6f", t);
  return buf;
}

TEST(TumTest, AssociateMatchesNearestWithinThresholdOnce) {
  std::vector<double> a = {1.00, 1.03, 1.10, 1.50};
  std::vector<double> b = {1.01, 1.025, 1.2, 1.49, 1.495};
  auto m = AssociateTimestamps(a, b, 0.02);
  // 1.03 takes 1.025 (0.005), so 1.00 takes 1.01; 1.10 has nothing within
  // 0.02; 1.50 takes 1.495, the nearer of two.
  ASSERT_EQ(m.size(), 3u);
  EXPECT_EQ(m[0], std::make_pair(size_t(0), size_t(0)));
  EXPECT_EQ(m[1], std::make_pair(size_t(1), size_t(1)));
  EXPECT_EQ(m[2], std::make_pair(size_t(3), size_t(4)));
}

TEST(TumTest, ReadsSequenceWithAssociationIntrinsicsDepthScaleAndPoses) {
  std::string dir = TempDir("seq") + "/rgbd_dataset_freiburg1_xyz";
  std::filesystem::create_directories(dir + "/rgb");
  std::filesystem::create_directories(dir + "/depth");
  std::ofstream rgb(dir + "/rgb.txt"), depth(dir + "/depth.txt"), gt(dir + "/groundtruth.txt");
  rgb << "# color images\n# file: 'x.bag'\n# timestamp filename\n";
  depth << "# depth maps\n# file: 'x.bag'\n# timestamp filename\n";
  gt << "# ground truth trajectory\n# file: 'x.bag'\n# timestamp tx ty tz qx qy qz qw\n";
  const double t0 = 1305031102.175304;
  const int n = 8;
  for (int i = 0; i < n; ++i) {
    double t = t0 + i / 30.0;
    std::string name = Ts(t) + ".png";
    cv::imwrite(dir + "/rgb/" + name, cv::Mat(48, 64, CV_8UC3, cv::Scalar(i, 2 * i, 3 * i)));
    rgb << Ts(t) << " rgb/" << name << "\n";
    // Depth 8 ms late, except frame 5 whose depth is 50 ms off: dropped.
    double td = t + (i == 5 ? 0.05 : 0.008);
    std::string dname = Ts(td) + ".png";
    cv::imwrite(dir + "/depth/" + dname, cv::Mat(48, 64, CV_16UC1, cv::Scalar(5000 + 500 * i)));
    depth << Ts(td) << " depth/" << dname << "\n";
  }
  // Ground truth at 100 Hz, missing around frame 2.
  for (int j = 0; j < 30; ++j) {
    double t = t0 - 0.003 + j * 0.01;
    if (std::abs(t - (t0 + 2 / 30.0)) < 0.025) continue;
    Eigen::Quaterniond q(Eigen::AngleAxisd(0.01 * j, Eigen::Vector3d(0.2, 1, 0.1).normalized()));
    gt << Ts(t) << " " << 0.1 * j << " " << -0.05 * j << " " << 1.5 << " " << q.x() << " " << q.y()
       << " " << q.z() << " " << q.w() << "\n";
  }
  rgb.close();
  depth.close();
  gt.close();

  auto seg = ReadSegment(dir);
  ASSERT_TRUE(seg.ok()) << seg.status();
  EXPECT_EQ(seg->format, "tum");
  EXPECT_EQ(seg->id, "rgbd_dataset_freiburg1_xyz");
  EXPECT_EQ(seg->width, 64);
  EXPECT_EQ(seg->height, 48);
  ASSERT_TRUE(seg->intrinsics.has_value());
  EXPECT_DOUBLE_EQ(seg->intrinsics->fx, 517.3);
  EXPECT_DOUBLE_EQ(seg->intrinsics->cy, 255.3);
  // Frames 2 (no pose) and 5 (no depth) are dropped.
  ASSERT_EQ(seg->frames.size(), size_t(n - 2));
  ASSERT_EQ(seg->world_from_cam.size(), seg->frames.size());
  std::vector<int> kept = {0, 1, 3, 4, 6, 7};
  for (size_t k = 0; k < kept.size(); ++k) {
    const int i = kept[k];
    EXPECT_NEAR(seg->frames[k].timestamp, t0 + i / 30.0, 1e-6);
    auto d = LoadFrameDepth(*seg, k);
    ASSERT_TRUE(d.ok()) << d.status();
    EXPECT_NEAR(d->at<float>(10, 10), (5000 + 500 * i) / 5000.0, 1e-6) << "depth scale 5000";
    // The pose is the ground-truth row nearest in time (100 Hz: within 5 ms).
    double t = t0 + i / 30.0;
    int j = int(std::lround((t - (t0 - 0.003)) / 0.01));
    Eigen::Quaterniond q(Eigen::AngleAxisd(0.01 * j, Eigen::Vector3d(0.2, 1, 0.1).normalized()));
    const Eigen::Matrix4d& m = seg->world_from_cam[k];
    EXPECT_NEAR(m(0, 3), 0.1 * j, 1e-9) << "frame " << i;
    EXPECT_NEAR(m(1, 3), -0.05 * j, 1e-9);
    EXPECT_NEAR(m(2, 3), 1.5, 1e-9);
    EXPECT_LT((m.topLeftCorner<3, 3>() - q.toRotationMatrix()).cwiseAbs().maxCoeff(), 1e-5);
  }
  EXPECT_EQ(TumIntrinsicsForFolder("/x/rgbd_dataset_freiburg3_long_office").fx, 535.4);
  EXPECT_EQ(TumIntrinsicsForFolder("/x/fr2_desk/").fx, 520.9);
  EXPECT_EQ(TumIntrinsicsForFolder("/x/other").fx, 525.0);
}

TEST(TumTest, BadListLineNamesFileAndLine) {
  std::string dir = TempDir("bad") + "/fr1_bad";
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/rgb.txt") << "# header\n1.0 rgb/1.png\n2.0\n";
  std::ofstream(dir + "/depth.txt") << "1.0 depth/1.png\n";
  auto seg = ReadSegment(dir);
  ASSERT_FALSE(seg.ok());
  EXPECT_NE(seg.status().message().find("rgb.txt:3"), std::string::npos) << seg.status();
}

}  // namespace
}  // namespace fleetcal::data
