#include "jobs/eval/export.h"

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <unistd.h>

#include <gtest/gtest.h>

#include "common/fs.h"
#include "common/geometry.h"
#include "jobs/eval/metrics.h"

namespace fleetcal::eval {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("fleetcal_eval_" + std::to_string(::getpid()) + "_" + name)).string();
}

TEST(TumTest, RoundTripKeepsPosesAndAte) {
  std::vector<TimedPose> poses, gt;
  for (int k = 0; k < 6; ++k) {
    TimedPose p;
    p.timestamp = 0.1 * k;
    p.world_from_cam.topLeftCorner<3, 3>() = ExpSO3(Eigen::Vector3d(0.01 * k, 0.2 * k, -0.1));
    p.world_from_cam.topRightCorner<3, 1>() = Eigen::Vector3d(0.1 * k * k, 0.02 * k, 1.0 * k);
    poses.push_back(p);
    p.world_from_cam.topRightCorner<3, 1>() += Eigen::Vector3d(0.01 * (k % 2), 0, 0);
    gt.push_back(p);
  }
  const std::string path = TempPath("traj.txt");
  ASSERT_TRUE(WriteTumTrajectory(path, poses).ok());
  auto back = ReadTumTrajectory(path);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->size(), poses.size());
  std::vector<Eigen::Matrix4d> a, b, g;
  for (size_t k = 0; k < poses.size(); ++k) {
    EXPECT_NEAR((*back)[k].timestamp, poses[k].timestamp, 1e-9);
    EXPECT_LT(((*back)[k].world_from_cam - poses[k].world_from_cam).norm(), 1e-7);
    a.push_back(poses[k].world_from_cam);
    b.push_back((*back)[k].world_from_cam);
    g.push_back(gt[k].world_from_cam);
  }
  // The evaluate job recomputes ATE from a stored trajectory: same number.
  auto ate_a = ComputeAteFromPoses(a, g);
  auto ate_b = ComputeAteFromPoses(b, g);
  ASSERT_TRUE(ate_a.ok() && ate_b.ok());
  EXPECT_GT(ate_a->rmse, 1e-4);
  EXPECT_NEAR(ate_a->rmse, ate_b->rmse, 1e-8);
  std::remove(path.c_str());
}

TEST(TumTest, ParseErrorsNameTheLine) {
  auto ok = ParseTumTrajectory("# header\n\n1 0 0 0 0 0 0 1\n");
  ASSERT_TRUE(ok.ok());
  EXPECT_EQ(ok->size(), 1u);
  auto bad = ParseTumTrajectory("# header\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("line 3"), std::string::npos) << bad.status();
  EXPECT_FALSE(ParseTumTrajectory("1 0 0 0 0 0 0 0\n").ok());  // zero quaternion
  EXPECT_FALSE(ParseTumTrajectory("1 0 0 nan 0 0 0 1\n").ok());
  EXPECT_FALSE(ReadTumTrajectory(TempPath("missing.txt")).ok());
}

TEST(PlyTest, BinaryLayout) {
  std::vector<ColoredPoint> pts(3);
  for (int k = 0; k < 3; ++k) {
    pts[k].position = Eigen::Vector3f(k, 2.0f * k, -1.0f);
    pts[k].rgb = {static_cast<uint8_t>(10 * k), 20, 30};
  }
  const std::string path = TempPath("cloud.ply");
  ASSERT_TRUE(WritePly(path, pts).ok());
  auto bytes = ReadFile(path);
  ASSERT_TRUE(bytes.ok());
  const size_t header_end = bytes->find("end_header\n");
  ASSERT_NE(header_end, std::string::npos);
  EXPECT_NE(bytes->find("element vertex 3"), std::string::npos);
  const size_t body = header_end + std::strlen("end_header\n");
  ASSERT_EQ(bytes->size() - body, 3u * 15u);
  float xyz[3];
  std::memcpy(xyz, bytes->data() + body + 15 * 2, 12);
  EXPECT_EQ(xyz[1], 4.0f);
  EXPECT_EQ(static_cast<uint8_t>((*bytes)[body + 15 * 2 + 12]), 20);
  std::remove(path.c_str());
}

}  // namespace
}  // namespace fleetcal::eval
