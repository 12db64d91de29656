// The point cloud's PLY reader and the bounded subsample the browser gets.
#include "scheduler/point_cloud_view.h"

#include <cstring>
#include <vector>

#include "scheduler/web_artifacts.h"

#include <gtest/gtest.h>

namespace fleetcal::scheduler::web {
namespace {

using nlohmann::json;

// A PLY as the evaluate handler writes it (eval::FormatPly's layout), with
// `extra` header lines after the properties.
std::string Ply(const std::vector<CloudPoint>& points, const std::string& extra = "") {
  std::string out = "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(points.size()) +
                    "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
                    "property uchar green\nproperty uchar blue\n" + extra + "end_header\n";
  for (const auto& p : points) {
    const float xyz[3] = {p.x, p.y, p.z};
    out.append(reinterpret_cast<const char*>(xyz), 12);
    out.push_back(static_cast<char>(p.r)), out.push_back(static_cast<char>(p.g)), out.push_back(static_cast<char>(p.b));
  }
  return out;
}

std::vector<CloudPoint> Line(int n) {
  std::vector<CloudPoint> points;
  for (int i = 0; i < n; ++i) points.push_back({0.5f * i, -1.0f, 2.0f + i, static_cast<uint8_t>(i % 256), 7, 200});
  return points;
}

TEST(ParsePlyTest, ReadsTheEvaluatedCloudBack) {
  const auto points = Line(300);
  auto parsed = ParsePly(Ply(points, "element face 0\nproperty list uchar int vertex_indices\n"));
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  ASSERT_EQ(parsed->size(), points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_EQ((*parsed)[i].x, points[i].x);
    EXPECT_EQ((*parsed)[i].z, points[i].z);
    EXPECT_EQ((*parsed)[i].r, points[i].r);
    EXPECT_EQ((*parsed)[i].b, 200);
  }
}

TEST(ParsePlyTest, ErrorsSayWhatIsWrong) {
  const std::string good = Ply(Line(10));
  auto ascii = good;
  ascii.replace(ascii.find("binary_little_endian"), 20, "ascii");
  EXPECT_NE(ParsePly(ascii).status().message().find("format 'ascii'"), std::string::npos);
  EXPECT_NE(ParsePly(good.substr(0, good.size() - 1)).status().message().find("10 vertices of 15 bytes announced, 149 bytes present"),
            std::string::npos);
  auto no_x = good;
  no_x.replace(no_x.find("float x"), 7, "float q");
  EXPECT_NE(ParsePly(no_x).status().message().find("lack x"), std::string::npos);
  EXPECT_FALSE(ParsePly("not a ply").ok());
}

TEST(PointCloudViewTest, SendsAtMostTheBoundSpreadOverTheWholeCloud) {
  const auto points = Line(1000);
  const std::vector<TumPose> cameras = {{Eigen::Vector3d(1, 2, 3), Eigen::Quaterniond::Identity()},
                                        {Eigen::Vector3d(0, 0, 0), Eigen::Quaterniond(0, 0, 0, 0)}};
  json v = PointCloudViewOf("j", points, cameras, 100);
  EXPECT_EQ(v["points_total"], 1000);
  EXPECT_EQ(v["points_shown"], 100);
  ASSERT_EQ(v["positions"].size(), 300u);
  EXPECT_EQ(v["colors"].size(), 300u);
  // Distinct points of the cloud, in file order, from all over it (z = 2 + index).
  std::vector<int> taken;
  for (size_t k = 2; k < v["positions"].size(); k += 3) taken.push_back(static_cast<int>(v["positions"][k].get<double>()) - 2);
  for (size_t k = 1; k < taken.size(); ++k) EXPECT_LT(taken[k - 1], taken[k]);
  EXPECT_LT(taken.front(), 100);
  EXPECT_GT(taken.back(), 900);
  int first_half = 0;
  for (int t : taken) first_half += t < 500 ? 1 : 0;
  EXPECT_GT(first_half, 30);
  EXPECT_LT(first_half, 70);
  EXPECT_EQ(v["bounds"]["min"][2].get<double>(), 2.0 + taken.front());
  // The same request gets the same points.
  EXPECT_EQ(PointCloudViewOf("j", points, cameras, 100)["positions"], v["positions"]);
  // The zero quaternion is no rotation: that camera is left out.
  ASSERT_EQ(v["cameras"].size(), 1u);
  EXPECT_EQ(v["cameras"][0]["rotation"], json({1, 0, 0, 0, 1, 0, 0, 0, 1}));
  EXPECT_EQ(PointCloudViewOf("j", points, {}, 5000)["points_shown"], 1000);
}

TEST(PointCloudViewTest, MaxPointsIsCheckedNamingTheParameter) {
  EXPECT_EQ(*ParseMaxPoints(""), kDefaultCloudPoints);
  EXPECT_EQ(*ParseMaxPoints("250"), 250);
  for (const char* bad : {"0", "-1", "12x", "x", "200001"}) {
    auto n = ParseMaxPoints(bad);
    ASSERT_FALSE(n.ok()) << bad;
    EXPECT_NE(n.status().message().find("max_points '" + std::string(bad) + "'"), std::string::npos);
  }
}

}  // namespace
}  // namespace fleetcal::scheduler::web
