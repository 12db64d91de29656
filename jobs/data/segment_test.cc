#include "jobs/data/segment.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <Eigen/Dense>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "jobs/data/synth.h"
#include "jobs/data/test_util.h"

namespace fleetcal::data {
namespace {
namespace fs = std::filesystem;
using testing::TempDir;

SynthOptions SmallOptions() {
  SynthOptions o;
  o.frames = 6;
  o.width = 96;
  o.height = 64;
  o.moving_cars = 0;
  return o;
}

// A small valid segment to break in the bad-input tests.
std::string MakeSegment(const std::string& name = "seg") {
  std::string dir = TempDir(name) + "/s";
  Status st = WriteSynthSegment(dir, "s", 7, SmallOptions());
  EXPECT_TRUE(st.ok()) << st;
  return dir;
}

void WriteText(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary | std::ios::trunc) << text;
}
std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

TEST(SegmentTest, SynthRoundTripGivesExactPosesIntrinsicsAndDepths) {
  const SynthOptions o = SmallOptions();
  std::string dir = TempDir("rt") + "/s";
  ASSERT_TRUE(WriteSynthSegment(dir, "rt", 11, o).ok());
  auto seg = ReadSegment(dir);
  ASSERT_TRUE(seg.ok()) << seg.status();
  EXPECT_EQ(seg->id, "rt");
  EXPECT_EQ(seg->format, "native");
  EXPECT_EQ(seg->width, o.width);
  EXPECT_EQ(seg->height, o.height);
  ASSERT_EQ(seg->frames.size(), size_t(o.frames));
  ASSERT_TRUE(seg->has_poses());
  ASSERT_TRUE(seg->has_depth());
  auto scene = SynthScene::Generate(11, o);
  ASSERT_TRUE(seg->intrinsics.has_value());
  EXPECT_DOUBLE_EQ(seg->intrinsics->fx, scene->intrinsics().fx);
  EXPECT_DOUBLE_EQ(seg->intrinsics->cy, scene->intrinsics().cy);
  for (int i = 0; i < o.frames; ++i) {
    // 17 significant digits in poses.txt: the doubles come back bit for bit.
    EXPECT_EQ(seg->world_from_cam[size_t(i)], scene->WorldFromCam(i)) << "frame " << i;
    SynthFrame truth = scene->Render(i);
    auto depth = LoadFrameDepth(*seg, size_t(i));
    ASSERT_TRUE(depth.ok()) << depth.status();
    int valid = 0;
    for (int v = 0; v < o.height; ++v) {
      for (int u = 0; u < o.width; ++u) {
        float want = truth.depth.at<float>(v, u), got = depth->at<float>(v, u);
        if (want > 0 && want < 65.5f) {
          ASSERT_NEAR(got, want, 0.0005f + 2e-5f * want) << "frame " << i << " (" << u << "," << v << ")";
          ++valid;
        } else {
          ASSERT_EQ(got, 0.0f);
        }
      }
    }
    EXPECT_GT(valid, o.width * o.height / 3);
    auto rgb = LoadFrameRgb(*seg, size_t(i));
    ASSERT_TRUE(rgb.ok());
    EXPECT_EQ(cv::norm(*rgb, truth.rgb, cv::NORM_INF), 0.0) << "PNG is lossless";
  }
}

// Ground-truth depth back-projected with ground-truth poses must land, in the
// next frame, where that frame's depth says: the multi-view geometry the
// calibration and the evaluation both rely on.
TEST(SegmentTest, GroundTruthDepthReprojectsIntoNextFrameToAPixel) {
  SynthOptions o = SmallOptions();
  o.width = 160;
  o.height = 120;
  o.frames = 4;
  std::string dir = TempDir("reproj") + "/s";
  ASSERT_TRUE(WriteSynthSegment(dir, "reproj", 3, o).ok());
  auto seg = ReadSegment(dir);
  ASSERT_TRUE(seg.ok()) << seg.status();
  const Intrinsics k = *seg->intrinsics;
  for (int i = 0; i + 1 < o.frames; ++i) {
    auto d0 = LoadFrameDepth(*seg, size_t(i));
    auto d1 = LoadFrameDepth(*seg, size_t(i + 1));
    ASSERT_TRUE(d0.ok() && d1.ok());
    const Eigen::Matrix4d cam1_from_cam0 = seg->world_from_cam[size_t(i + 1)].inverse() * seg->world_from_cam[size_t(i)];
    const Eigen::Matrix4d cam0_from_cam1 = cam1_from_cam0.inverse();
    int tested = 0, within = 0;
    for (int v = 0; v < o.height; ++v) {
      for (int u = 0; u < o.width; ++u) {
        double z = d0->at<float>(v, u);
        if (z <= 0) continue;
        Eigen::Vector4d p0((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z, 1);
        Eigen::Vector4d p1 = cam1_from_cam0 * p0;
        if (p1.z() <= 0.1) continue;
        double u1 = k.fx * p1.x() / p1.z() + k.cx, v1 = k.fy * p1.y() / p1.z() + k.cy;
        const int iu = int(std::floor(u1)), iv = int(std::floor(v1));
        if (iu < 0 || iv < 0 || iu + 1 >= o.width || iv + 1 >= o.height) continue;
        ++tested;
        // The next frame's depth on the pixel cell around the projection must
        // bracket the projected depth (grazing facades change depth quickly
        // from pixel to pixel), and one of the cell's pixels, back-projected
        // with its own depth, must come back to within a pixel of (u, v).
        double lo = 1e9, hi = -1e9, best = 1e9;
        for (int dv = 0; dv <= 1; ++dv) {
          for (int du = 0; du <= 1; ++du) {
            double z1 = d1->at<float>(iv + dv, iu + du);
            if (z1 <= 0) continue;
            lo = std::min(lo, z1);
            hi = std::max(hi, z1);
            Eigen::Vector4d q1((iu + du - k.cx) / k.fx * z1, (iv + dv - k.cy) / k.fy * z1, z1, 1);
            Eigen::Vector4d q0 = cam0_from_cam1 * q1;
            double u0 = k.fx * q0.x() / q0.z() + k.cx, v0 = k.fy * q0.y() / q0.z() + k.cy;
            best = std::min(best, std::hypot(u0 - u, v0 - v));
          }
        }
        const double tol = 0.005 * p1.z() + 0.002;
        if (lo - tol <= p1.z() && p1.z() <= hi + tol && best <= 1.0) ++within;
      }
    }
    ASSERT_GT(tested, o.width * o.height / 3);
    // Occlusion boundaries and pixels seen only by frame i are the rest.
    EXPECT_GT(double(within) / tested, 0.97) << "frames " << i << "->" << i + 1;
  }
}

TEST(SegmentTest, MissingFolderAndNonSegment) {
  auto r = ReadSegment(TempDir("missing") + "/nope");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("nope"), std::string::npos);
  auto empty = ReadSegment(TempDir("empty"));
  ASSERT_FALSE(empty.ok());
  EXPECT_NE(empty.status().message().find("meta.json"), std::string::npos);
}

TEST(SegmentTest, MalformedMetaJsonNamesFileAndLine) {
  std::string dir = MakeSegment();
  WriteText(dir + "/meta.json", "{\n  \"id\": \"x\",\n  \"width\": 96,,\n}\n");
  auto r = ReadSegment(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("meta.json"), std::string::npos) << r.status();
  EXPECT_NE(r.status().message().find("line 3"), std::string::npos) << r.status();

  WriteText(dir + "/meta.json", R"({"id": "x", "width": 96})");
  r = ReadSegment(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("'height'"), std::string::npos) << r.status();
}

TEST(SegmentTest, MalformedPosesNameFileAndLine) {
  std::string dir = MakeSegment();
  std::string poses = ReadText(dir + "/poses.txt");
  // Line 3 loses its last number.
  std::vector<std::string> lines;
  std::istringstream in(poses);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_GE(lines.size(), 3u);
  lines[2] = lines[2].substr(0, lines[2].rfind(' '));
  std::string broken;
  for (const auto& l : lines) broken += l + "\n";
  WriteText(dir + "/poses.txt", broken);
  auto r = ReadSegment(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("poses.txt:3"), std::string::npos) << r.status();

  // A matrix that is not a rotation.
  auto rot = ParsePoses("0 2 0 0 0  0 1 0 0  0 0 1 0\n", "p.txt");
  ASSERT_FALSE(rot.ok());
  EXPECT_NE(rot.status().message().find("p.txt:1"), std::string::npos);
  EXPECT_NE(rot.status().message().find("orthonormal"), std::string::npos);
  auto word = ParsePoses("# header\n\n0 1 0 0 0 0 1 0 0 0 0 1 abc\n", "p.txt");
  ASSERT_FALSE(word.ok());
  EXPECT_NE(word.status().message().find("p.txt:3"), std::string::npos) << word.status();

  // A frame without a pose.
  std::istringstream again(poses);
  std::string missing;
  int n = 0;
  for (std::string l; std::getline(again, l); ++n) {
    if (n != 2) missing += l + "\n";
  }
  WriteText(dir + "/poses.txt", missing);
  r = ReadSegment(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("no pose for frame"), std::string::npos) << r.status();
}

TEST(SegmentTest, TruncatedImagesAreDataLoss) {
  std::string dir = MakeSegment();
  const std::string png = dir + "/images/000002.png";
  std::string bytes = ReadText(png);
  WriteText(png, bytes.substr(0, bytes.size() / 2));
  auto r = ReadSegment(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("000002.png"), std::string::npos) << r.status();

  // The same for a JPEG frame.
  std::string dir2 = MakeSegment("jpg");
  cv::Mat img = cv::imread(dir2 + "/images/000001.png");
  fs::remove(dir2 + "/images/000001.png");
  ASSERT_TRUE(cv::imwrite(dir2 + "/images/000001.jpg", img));
  ASSERT_TRUE(ReadSegment(dir2).ok()) << "a complete JPEG is fine";
  std::string jpg = ReadText(dir2 + "/images/000001.jpg");
  WriteText(dir2 + "/images/000001.jpg", jpg.substr(0, jpg.size() - 100));
  r = ReadSegment(dir2);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("000001.jpg"), std::string::npos) << r.status();

  WriteText(dir2 + "/images/000001.jpg", "not an image");
  r = ReadSegment(dir2);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("000001.jpg"), std::string::npos) << r.status();
}

TEST(SegmentTest, MixedFrameSizesAndBadDepth) {
  std::string dir = MakeSegment();
  ASSERT_TRUE(cv::imwrite(dir + "/images/000003.png", cv::Mat(32, 48, CV_8UC3, cv::Scalar(1, 2, 3))));
  auto r = ReadSegment(dir);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("000003.png"), std::string::npos) << r.status();
  EXPECT_NE(r.status().message().find("48x32"), std::string::npos) << r.status();

  std::string dir2 = MakeSegment("depth");
  ASSERT_TRUE(cv::imwrite(dir2 + "/depth/000001.png", cv::Mat(64, 96, CV_8UC1, cv::Scalar(9))));
  r = ReadSegment(dir2);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("depth/000001.png"), std::string::npos) << r.status();

  std::string dir3 = MakeSegment("stray");
  WriteText(dir3 + "/images/notes.txt", "x");
  r = ReadSegment(dir3);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("notes.txt"), std::string::npos) << r.status();

  std::string dir4 = MakeSegment("noimages");
  fs::remove_all(dir4 + "/images");
  r = ReadSegment(dir4);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("images"), std::string::npos) << r.status();
}

TEST(SegmentTest, OptionalGroundTruthMayBeAbsent) {
  std::string dir = MakeSegment();
  fs::remove(dir + "/poses.txt");
  fs::remove_all(dir + "/depth");
  WriteText(dir + "/meta.json", R"({"id": "bare", "width": 96, "height": 64})");
  auto r = ReadSegment(dir);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->has_poses());
  EXPECT_FALSE(r->has_depth());
  EXPECT_FALSE(r->intrinsics.has_value());
  EXPECT_EQ(r->frames.size(), 6u);
  EXPECT_FALSE(LoadFrameDepth(*r, 0).ok());
}

TEST(SplitTest, FirstHundredCalibrateRestTest) {
  Split s = SplitFrames(198);
  // 198 < 200: proportional, round(198 / 2) = 99.
  EXPECT_EQ(s.calibration.size(), 99u);
  s = SplitFrames(250);
  ASSERT_EQ(s.calibration.size(), 100u);
  ASSERT_EQ(s.test.size(), 150u);
  EXPECT_EQ(s.calibration.back(), 99);
  EXPECT_EQ(s.test.front(), 100);
  s = SplitFrames(40);
  EXPECT_EQ(s.calibration.size(), 20u);
  EXPECT_EQ(s.test.size(), 20u);
  s = SplitFrames(2);
  EXPECT_EQ(s.calibration.size(), 1u);
  EXPECT_EQ(s.test.size(), 1u);
  s = SplitFrames(1);
  EXPECT_EQ(s.calibration.size(), 1u);
  EXPECT_TRUE(s.test.empty());
  SplitOptions custom;
  custom.calibration_frames = 30;
  s = SplitFrames(250, custom);
  EXPECT_EQ(s.calibration.size(), 30u);
}

TEST(SplitTest, SampleFramesIsSeededDistinctSortedSubset) {
  std::vector<int> pool;
  for (int i = 0; i < 100; ++i) pool.push_back(i * 2);
  auto a = SampleFrames(pool, 10, 0);
  auto b = SampleFrames(pool, 10, 0);
  auto c = SampleFrames(pool, 10, 1);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  ASSERT_EQ(a.size(), 10u);
  std::set<int> uniq(a.begin(), a.end());
  EXPECT_EQ(uniq.size(), 10u);
  EXPECT_TRUE(std::is_sorted(a.begin(), a.end()));
  for (int x : a) EXPECT_EQ(x % 2, 0);
  EXPECT_EQ(SampleFrames({5, 3}, 10, 0), (std::vector<int>{3, 5}));
  // Every element of the pool is reachable: over many seeds all get drawn.
  std::set<int> seen;
  for (uint64_t seed = 0; seed < 200; ++seed)
    for (int x : SampleFrames(pool, 10, seed)) seen.insert(x);
  EXPECT_EQ(seen.size(), pool.size());
}

TEST(SplitTest, EvenFramesAreEveryKthOfThePool) {
  std::vector<int> pool;
  for (int i = 0; i < 100; ++i) pool.push_back(i);
  EXPECT_EQ(EvenFrames(pool, 10), (std::vector<int>{0, 10, 20, 30, 40, 50, 60, 70, 80, 90}));
  EXPECT_EQ(EvenFrames({0, 1, 2, 3, 4, 5, 6}, 3), (std::vector<int>{0, 2, 4}));
  EXPECT_EQ(EvenFrames({7, 9}, 5), (std::vector<int>{7, 9}));  // all of a small pool
  EXPECT_TRUE(EvenFrames(pool, 0).empty());
}

}  // namespace
}  // namespace fleetcal::data
