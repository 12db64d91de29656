// COLMAP's text model read back by a small reader of its own (not the
// writer's code): camera centres against the TUM trajectory of the same
// poses, the quaternion convention (w first, world-to-camera) and the pixel
// convention (a pixel the aligner back-projects projects, by COLMAP's PINHOLE
// model, to that pixel's centre).
#include "jobs/eval/colmap_text.h"

#include <cmath>
#include <map>
#include <sstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include "common/geometry.h"
#include "jobs/align/align.h"

namespace fleetcal::eval {
namespace {

struct ReadCamera {
  std::string model;
  int width = 0, height = 0;
  std::vector<double> params;
};
struct ReadImage {
  Eigen::Quaterniond q;
  Eigen::Vector3d t;
  int camera = 0;
  std::string name;
  Eigen::Vector3d Centre() const { return -(q.toRotationMatrix().transpose() * t); }
};

std::vector<std::string> DataLines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line))
    if (line.empty() || line[0] != '#') out.push_back(line);
  return out;
}

std::map<int, ReadCamera> ReadCameras(const std::string& text) {
  std::map<int, ReadCamera> out;
  for (const auto& line : DataLines(text)) {
    std::istringstream f(line);
    int id;
    ReadCamera c;
    f >> id >> c.model >> c.width >> c.height;
    for (double p; f >> p;) c.params.push_back(p);
    out[id] = c;
  }
  return out;
}

// images.txt: two lines per image, the second (2D points) possibly empty.
std::map<int, ReadImage> ReadImages(const std::string& text, std::vector<std::string>* points_lines) {
  std::map<int, ReadImage> out;
  const auto lines = DataLines(text);
  for (size_t k = 0; k < lines.size(); k += 2) {
    std::istringstream f(lines[k]);
    int id;
    double qw, qx, qy, qz;
    ReadImage im;
    f >> id >> qw >> qx >> qy >> qz >> im.t.x() >> im.t.y() >> im.t.z() >> im.camera >> im.name;
    im.q = Eigen::Quaterniond(qw, qx, qy, qz);
    out[id] = im;
    points_lines->push_back(k + 1 < lines.size() ? lines[k + 1] : "<missing>");
  }
  return out;
}

Reconstruction TestReconstruction() {
  Reconstruction r;
  r.scene = "s";
  r.width = 64;
  r.height = 48;
  for (int k = 0; k < 5; ++k) {
    ReconstructionView v;
    v.image_name = "00000" + std::to_string(k) + ".png";
    v.timestamp = 0.1 * k;
    v.focal = 50.0 + 3.25 * k;
    v.world_from_cam.topLeftCorner<3, 3>() = ExpSO3(Eigen::Vector3d(0.1 * k, -0.3 + 0.2 * k, 0.05 * k * k));
    v.world_from_cam.topRightCorner<3, 1>() = Eigen::Vector3d(1.5 * k, -0.25 * k, 12.0 + 0.5 * k * k);
    r.views.push_back(v);
  }
  return r;
}

TEST(ColmapTextTest, CameraCentresAreTheTumTrajectoryAndFocalsTheFittedOnes) {
  const Reconstruction r = TestReconstruction();
  const ColmapTextModel m = FormatColmapText(r, {});
  const auto cameras = ReadCameras(m.cameras);
  std::vector<std::string> points2d;
  const auto images = ReadImages(m.images, &points2d);
  std::vector<TimedPose> poses;
  for (const auto& v : r.views) poses.push_back({v.timestamp, v.world_from_cam});
  auto tum = ParseTumTrajectory(FormatTumTrajectory(poses));
  ASSERT_TRUE(tum.ok()) << tum.status();
  ASSERT_EQ(images.size(), r.views.size());
  ASSERT_EQ(cameras.size(), r.views.size());
  for (size_t k = 0; k < r.views.size(); ++k) {
    const ReadImage& im = images.at(static_cast<int>(k) + 1);
    EXPECT_EQ(im.name, r.views[k].image_name);
    EXPECT_EQ(points2d[k], "") << "no 2D points";
    EXPECT_NEAR(im.q.norm(), 1.0, 1e-12);
    EXPECT_GE(im.q.w(), 0.0);
    EXPECT_LT((im.Centre() - (*tum)[k].world_from_cam.topRightCorner<3, 1>()).norm(), 1e-6) << k;
    const ReadCamera& c = cameras.at(im.camera);
    EXPECT_EQ(c.model, "PINHOLE");
    EXPECT_EQ(c.width, r.width);
    EXPECT_EQ(c.height, r.height);
    ASSERT_EQ(c.params.size(), 4u);
    EXPECT_EQ(c.params[0], r.views[k].focal);
    EXPECT_EQ(c.params[1], r.views[k].focal);
  }
}

TEST(ColmapTextTest, QuaternionIsWorldToCameraWithWFirst) {
  Reconstruction r;
  r.width = 64;
  r.height = 48;
  ReconstructionView v;
  v.image_name = "a.png";
  v.focal = 40;
  // Camera-to-world: a quarter turn about the world's z axis, at (1, 2, 3).
  v.world_from_cam.topLeftCorner<3, 3>() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  v.world_from_cam.topRightCorner<3, 1>() = Eigen::Vector3d(1, 2, 3);
  r.views = {v};
  std::vector<std::string> points2d;
  const auto images = ReadImages(FormatColmapText(r, {}).images, &points2d);
  const ReadImage& im = images.at(1);
  // World-to-camera turns the other way: (w, x, y, z) = (cos 45, 0, 0, -sin 45).
  EXPECT_NEAR(im.q.w(), std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(im.q.x(), 0.0, 1e-12);
  EXPECT_NEAR(im.q.y(), 0.0, 1e-12);
  EXPECT_NEAR(im.q.z(), -std::sqrt(0.5), 1e-12);
  // t = -R_cw c: the world point (1, 2, 3) is the camera's origin.
  EXPECT_LT((im.q.toRotationMatrix() * Eigen::Vector3d(1, 2, 3) + im.t).norm(), 1e-12);
}

TEST(ColmapTextTest, AnAlignedPixelProjectsToItsCentreInColmapsModel) {
  Reconstruction r = TestReconstruction();
  const ColmapTextModel m = FormatColmapText(r, {});
  const auto cameras = ReadCameras(m.cameras);
  std::vector<std::string> points2d;
  const auto images = ReadImages(m.images, &points2d);
  for (size_t k = 0; k < r.views.size(); ++k) {
    const auto& v = r.views[k];
    const int u = 10 + static_cast<int>(k), row = 37 - static_cast<int>(k);
    const Eigen::Vector3d in_cam = align::BackProject(u, row, 4.5, v.focal, r.width, r.height);
    const Eigen::Vector3d world =
        v.world_from_cam.topLeftCorner<3, 3>() * in_cam + v.world_from_cam.topRightCorner<3, 1>();
    const ReadImage& im = images.at(static_cast<int>(k) + 1);
    const ReadCamera& c = cameras.at(im.camera);
    const Eigen::Vector3d x = im.q.toRotationMatrix() * world + im.t;
    EXPECT_NEAR(c.params[0] * x.x() / x.z() + c.params[2], u + 0.5, 1e-9) << k;
    EXPECT_NEAR(c.params[1] * x.y() / x.z() + c.params[3], row + 0.5, 1e-9) << k;
  }
}

TEST(ColmapTextTest, PointsComeFromThePlyWithTheirColours) {
  std::vector<ColoredPoint> cloud = {{Eigen::Vector3f(1.5f, -2.25f, 3.0f), {255, 0, 7}},
                                     {Eigen::Vector3f(-0.125f, 4.0f, 8.5f), {1, 2, 3}}};
  auto back = ParsePly(FormatPly(cloud));
  ASSERT_TRUE(back.ok()) << back.status();
  const auto lines = DataLines(FormatColmapText(TestReconstruction(), *back).points3d);
  ASSERT_EQ(lines.size(), cloud.size());
  for (size_t k = 0; k < cloud.size(); ++k) {
    std::istringstream f(lines[k]);
    int id, red, green, blue;
    double x, y, z, error;
    f >> id >> x >> y >> z >> red >> green >> blue >> error;
    EXPECT_EQ(id, static_cast<int>(k) + 1);
    EXPECT_EQ(Eigen::Vector3f(x, y, z), cloud[k].position);
    EXPECT_EQ(red, cloud[k].rgb[0]);
    EXPECT_EQ(green, cloud[k].rgb[1]);
    EXPECT_EQ(blue, cloud[k].rgb[2]);
    std::string rest;
    EXPECT_FALSE(f >> rest) << "no track";
  }
}

TEST(ColmapTextTest, ReconstructionRoundTripsAndBadOnesAreNamed) {
  const Reconstruction r = TestReconstruction();
  auto back = ParseReconstruction(FormatReconstruction(r));
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->views.size(), r.views.size());
  EXPECT_EQ(back->width, 64);
  for (size_t k = 0; k < r.views.size(); ++k) {
    EXPECT_EQ(back->views[k].focal, r.views[k].focal);
    EXPECT_EQ(back->views[k].world_from_cam, r.views[k].world_from_cam);
    EXPECT_EQ(back->views[k].image_name, r.views[k].image_name);
  }
  std::string bad = FormatReconstruction(r);
  bad.replace(bad.find("\"focal\""), 7, "\"focus\"");
  auto st = ParseReconstruction(bad);
  EXPECT_EQ(st.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.status().message().find("view 0: 'focal'"), std::string::npos) << st.status();
  EXPECT_FALSE(ParseReconstruction("[]").ok());
  EXPECT_FALSE(ParsePly("ply\nformat ascii 1.0\n").ok());
  std::string short_ply = FormatPly({{Eigen::Vector3f(1, 2, 3), {1, 2, 3}}});
  short_ply.pop_back();
  EXPECT_FALSE(ParsePly(short_ply).ok());
}

}  // namespace
}  // namespace fleetcal::eval
