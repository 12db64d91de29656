#include "jobs/data/waymo_import.h"

#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "jobs/data/segment.h"
#include "jobs/data/test_util.h"
#include "jobs/data/tfrecord.h"
#include "waymo_frame.pb.h"

namespace fleetcal::data {
namespace {
namespace fs = std::filesystem;
using testing::TempDir;

void SetTransform(const Eigen::Matrix4d& m, waymo::Transform* t) {
  t->clear_transform();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) t->add_transform(m(r, c));
}

Eigen::Matrix4d Rigid(double yaw, double pitch, const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                             Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitY())).toRotationMatrix();
  m.topRightCorner<3, 1>() = t;
  return m;
}

struct Fixture {
  std::string path;
  Eigen::Matrix4d vehicle_from_cam;
  std::vector<Eigen::Matrix4d> world_from_vehicle;
};

// A tfrecord of `n` frames with FRONT and SIDE_LEFT cameras, written here.
Fixture WriteTfrecord(const std::string& dir, int n, Eigen::Matrix4d vehicle_from_cam) {
  Fixture f;
  f.path = dir + "/segment-123_with_camera_labels.tfrecord";
  f.vehicle_from_cam = vehicle_from_cam;
  std::vector<uchar> jpeg;
  cv::imencode(".jpg", cv::Mat(40, 64, CV_8UC3, cv::Scalar(30, 90, 200)), jpeg);
  std::ofstream out(f.path, std::ios::binary);
  for (int i = 0; i < n; ++i) {
    waymo::Frame frame;
    frame.mutable_context()->set_name("segment-123");
    auto* side = frame.mutable_context()->add_camera_calibrations();
    side->set_name(waymo::CameraName::SIDE_LEFT);
    for (double v : {1.0, 1.0, 1.0, 1.0}) side->add_intrinsic(v);
    SetTransform(Eigen::Matrix4d::Identity(), side->mutable_extrinsic());
    auto* cal = frame.mutable_context()->add_camera_calibrations();
    cal->set_name(waymo::CameraName::FRONT);
    for (double v : {2055.5, 2054.9, 31.5, 19.25, -0.3, 0.1, 0.0, 0.0, 0.0}) cal->add_intrinsic(v);
    SetTransform(vehicle_from_cam, cal->mutable_extrinsic());
    cal->set_width(64);
    cal->set_height(40);
    frame.set_timestamp_micros(1000000LL + 100000LL * i);
    Eigen::Matrix4d wv = Rigid(0.05 * i, 0.01 * i, Eigen::Vector3d(1200.0 + 1.1 * i, -340.0 + 0.2 * i, 5.0));
    f.world_from_vehicle.push_back(wv);
    SetTransform(wv, frame.mutable_pose());
    for (auto name : {waymo::CameraName::SIDE_LEFT, waymo::CameraName::FRONT}) {
      auto* im = frame.add_images();
      im->set_name(name);
      im->set_image(std::string(jpeg.begin(), jpeg.end()));
      SetTransform(wv, im->mutable_pose());
    }
    out << EncodeTFRecord(frame.SerializeAsString());
  }
  return f;
}

TEST(TfrecordTest, Crc32cMatchesKnownValue) {
  // The standard CRC-32C check value.
  EXPECT_EQ(Crc32c("123456789", 9), 0xE3069283U);
  EXPECT_EQ(Crc32c("", 0), 0u);
}

TEST(WaymoImportTest, ImportsFrontCameraPosesAndIntrinsics) {
  std::string dir = TempDir("ok");
  const Eigen::Matrix4d vehicle_from_cam = Rigid(0.02, -0.01, Eigen::Vector3d(1.5, -0.1, 2.0));
  Fixture f = WriteTfrecord(dir, 4, vehicle_from_cam);
  auto r = ImportWaymoSegment(f.path, dir + "/seg");
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->id, "segment-123");
  EXPECT_EQ(r->frames, 4);
  ReadOptions full;
  full.decode = true;
  auto seg = ReadSegment(dir + "/seg", full);
  ASSERT_TRUE(seg.ok()) << seg.status();
  EXPECT_EQ(seg->id, "segment-123");
  EXPECT_EQ(seg->camera, "FRONT");
  EXPECT_EQ(seg->width, 64);
  EXPECT_EQ(seg->height, 40);
  ASSERT_TRUE(seg->intrinsics.has_value());
  EXPECT_DOUBLE_EQ(seg->intrinsics->fx, 2055.5);
  EXPECT_DOUBLE_EQ(seg->intrinsics->fy, 2054.9);
  EXPECT_DOUBLE_EQ(seg->intrinsics->cx, 31.5);
  EXPECT_DOUBLE_EQ(seg->intrinsics->cy, 19.25);
  ASSERT_EQ(seg->world_from_cam.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    const Eigen::Matrix4d& m = seg->world_from_cam[size_t(i)];
    // Independent of the importer's matrix: the OpenCV optical axis (z) is
    // the Waymo camera's x, OpenCV's right (x) its -y, OpenCV's down (y) its -z.
    Eigen::Matrix3d world_from_waymo_cam = (f.world_from_vehicle[size_t(i)] * vehicle_from_cam).topLeftCorner<3, 3>();
    EXPECT_LT((m.col(2).head<3>() - world_from_waymo_cam.col(0)).norm(), 1e-9);
    EXPECT_LT((m.col(0).head<3>() + world_from_waymo_cam.col(1)).norm(), 1e-9);
    EXPECT_LT((m.col(1).head<3>() + world_from_waymo_cam.col(2)).norm(), 1e-9);
    Eigen::Vector3d centre = (f.world_from_vehicle[size_t(i)] * vehicle_from_cam).topRightCorner<3, 1>();
    EXPECT_LT((m.topRightCorner<3, 1>() - centre).norm(), 1e-9);
  }
  // A point 10 m ahead of the vehicle on the camera's axis projects to the
  // principal point of an identity-mounted camera.
  std::string dir2 = TempDir("ident");
  Fixture g = WriteTfrecord(dir2, 1, Eigen::Matrix4d::Identity());
  ASSERT_TRUE(ImportWaymoSegment(g.path, dir2 + "/seg").ok());
  auto seg2 = ReadSegment(dir2 + "/seg");
  ASSERT_TRUE(seg2.ok());
  Eigen::Vector4d ahead_world = g.world_from_vehicle[0] * Eigen::Vector4d(10, 0, 0, 1);
  Eigen::Vector4d in_cam = seg2->world_from_cam[0].inverse() * ahead_world;
  EXPECT_NEAR(in_cam.z(), 10, 1e-9);
  EXPECT_NEAR(in_cam.x(), 0, 1e-9);
  Eigen::Vector4d left_world = g.world_from_vehicle[0] * Eigen::Vector4d(10, 1, 0, 1);
  EXPECT_LT((seg2->world_from_cam[0].inverse() * left_world).x(), -0.5) << "Waymo left is OpenCV -x";
}

TEST(WaymoImportTest, CorruptRecordFailsAndWritesNothing) {
  std::string dir = TempDir("corrupt");
  Fixture f = WriteTfrecord(dir, 3, Eigen::Matrix4d::Identity());
  std::string bytes;
  {
    std::ifstream in(f.path, std::ios::binary);
    bytes.assign((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  }
  // Flip one byte in the last record's data.
  std::string flipped = bytes;
  flipped[flipped.size() - 40] ^= 0x5A;
  std::ofstream(f.path, std::ios::binary | std::ios::trunc) << flipped;
  auto r = ImportWaymoSegment(f.path, dir + "/seg");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("record 2"), std::string::npos) << r.status();
  EXPECT_NE(r.status().message().find("checksum"), std::string::npos) << r.status();
  EXPECT_FALSE(fs::exists(dir + "/seg"));
  EXPECT_FALSE(fs::exists(dir + "/seg.tmp-import"));

  // Truncated file.
  std::ofstream(f.path, std::ios::binary | std::ios::trunc) << bytes.substr(0, bytes.size() - 7);
  r = ImportWaymoSegment(f.path, dir + "/seg");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("truncated"), std::string::npos) << r.status();
  EXPECT_FALSE(fs::exists(dir + "/seg"));

  // Records that are not Frames.
  std::ofstream(f.path, std::ios::binary | std::ios::trunc) << EncodeTFRecord("\xff\xff\xff garbage");
  r = ImportWaymoSegment(f.path, dir + "/seg");
  ASSERT_FALSE(r.ok());
  EXPECT_FALSE(fs::exists(dir + "/seg"));

  EXPECT_EQ(ImportWaymoSegment(dir + "/missing.tfrecord", dir + "/seg").status().code(), StatusCode::kNotFound);
}

TEST(WaymoImportTest, MissingCameraAndExistingOutput) {
  std::string dir = TempDir("nocam");
  Fixture f = WriteTfrecord(dir, 2, Eigen::Matrix4d::Identity());
  WaymoImportOptions o;
  o.camera = 3;  // FRONT_RIGHT is not in the file
  auto r = ImportWaymoSegment(f.path, dir + "/seg", o);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("no calibration for camera 3"), std::string::npos) << r.status();
  EXPECT_FALSE(fs::exists(dir + "/seg"));
  ASSERT_TRUE(ImportWaymoSegment(f.path, dir + "/seg").ok());
  r = ImportWaymoSegment(f.path, dir + "/seg");
  EXPECT_EQ(r.status().code(), StatusCode::kAlreadyExists);
  o = WaymoImportOptions();
  o.overwrite = true;
  EXPECT_TRUE(ImportWaymoSegment(f.path, dir + "/seg", o).ok());
}

}  // namespace
}  // namespace fleetcal::data
