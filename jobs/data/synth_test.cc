#include "jobs/data/synth.h"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "jobs/data/synth_internal.h"
#include "jobs/data/test_util.h"

namespace fleetcal::data {
namespace {
using testing::TempDir;

SynthOptions Tiny(SynthDomain domain = SynthDomain::kDay) {
  SynthOptions o;
  o.frames = 20;
  o.width = 64;
  o.height = 48;
  o.domain = domain;
  return o;
}

SynthOptions TinyClutter() {
  SynthOptions o = Tiny();
  o.scenery = SynthScenery::kClutter;
  return o;
}

TEST(SynthTest, DeterministicPerSeed) {
  for (const SynthOptions& o : {Tiny(), TinyClutter()}) {
    auto a = SynthScene::Generate(5, o);
    auto b = SynthScene::Generate(5, o);
    auto c = SynthScene::Generate(6, o);
    SynthFrame fa = a->Render(7), fb = b->Render(7), fc = c->Render(7);
    EXPECT_EQ(cv::norm(fa.rgb, fb.rgb, cv::NORM_INF), 0.0) << SynthSceneryName(o.scenery);
    EXPECT_EQ(cv::norm(fa.depth, fb.depth, cv::NORM_INF), 0.0);
    EXPECT_EQ(fa.world_from_cam, fb.world_from_cam);
    EXPECT_GT(cv::norm(fa.depth, fc.depth, cv::NORM_INF), 0.0);
  }
  EXPECT_NE(SynthSceneSeed(0, 0), SynthSceneSeed(0, 1));
  EXPECT_NE(SynthSceneSeed(0, 1), SynthSceneSeed(1, 0));
}

TEST(SynthTest, ClutterIsItsOwnGeometryOnTheStreetsCameraPath) {
  auto street = SynthScene::Generate(5, Tiny());
  auto clutter = SynthScene::Generate(5, TinyClutter());
  SynthFrame a = clutter->Render(7), s = street->Render(7);
  EXPECT_GT(cv::norm(a.depth, s.depth, cv::NORM_INF), 1.0);
  // Same intrinsics and forward speed; the path itself may sway and turn more.
  EXPECT_EQ(clutter->intrinsics().fx, street->intrinsics().fx);
  const double dz_clutter = clutter->WorldFromCam(10)(2, 3) - clutter->WorldFromCam(0)(2, 3);
  const double dz_street = street->WorldFromCam(10)(2, 3) - street->WorldFromCam(0)(2, 3);
  EXPECT_NEAR(dz_clutter, dz_street, 0.05 * dz_street);
  EXPECT_FALSE(ParseSynthScenery("forest").ok());
  EXPECT_NE(ParseSynthScenery("forest").status().message().find("forest"), std::string::npos);
  EXPECT_EQ(*ParseSynthScenery("clutter"), SynthScenery::kClutter);
}

TEST(SynthTest, ClutterKeepsTheCorridorClearAndSpreadsDepthOverTheImage) {
  // The camera never drives into an object, and the upper half of a clutter
  // image (above the road) holds near and far surfaces alike, where a street's
  // facades sit at the few metres of the sidewalk.
  for (uint64_t seed = 0; seed < 6; ++seed) {
    auto clutter = SynthScene::Generate(seed, TinyClutter());
    float nearest = 1e9f;
    std::vector<float> upper;
    for (int f = 0; f < TinyClutter().frames; f += 3) {
      SynthFrame fr = clutter->Render(f);
      for (int v = 0; v < fr.depth.rows; ++v)
        for (int u = 0; u < fr.depth.cols; ++u) {
          const float d = fr.depth.at<float>(v, u);
          if (d <= 0) continue;
          nearest = std::min(nearest, d);
          if (v < fr.depth.rows / 2) upper.push_back(d);
        }
    }
    EXPECT_GT(nearest, 0.5f) << "seed " << seed;
    ASSERT_GT(upper.size(), 100u) << "seed " << seed;
    std::sort(upper.begin(), upper.end());
    const float p10 = upper[upper.size() / 10], p90 = upper[upper.size() * 9 / 10];
    EXPECT_GT(p90 / p10, 3.0f) << "seed " << seed << ": depth 10-90 % " << p10 << " to " << p90;
  }
}

TEST(SynthTest, CameraMovesForwardAtDrivingSpeedWithSmallRotations) {
  SynthOptions o = Tiny();
  for (uint64_t seed = 0; seed < 10; ++seed) {
    auto s = SynthScene::Generate(seed, o);
    for (int i = 0; i + 1 < o.frames; ++i) {
      Eigen::Matrix4d a = s->WorldFromCam(i), b = s->WorldFromCam(i + 1);
      Eigen::Vector3d step = b.topRightCorner<3, 1>() - a.topRightCorner<3, 1>();
      double speed = step.norm() * o.fps;
      EXPECT_GT(speed, 4.0) << "seed " << seed;
      EXPECT_LT(speed, 16.5) << "seed " << seed;
      // Forward is the camera's +z, pointing down the street (+z in the world).
      EXPECT_GT(a(2, 2), 0.99);
      EXPECT_GT(step.z(), 0);
    }
    // Camera above the road (y down): a negative y of about a car's height.
    double y = s->WorldFromCam(0)(1, 3);
    EXPECT_LT(y, -1.0);
    EXPECT_GT(y, -2.5);
  }
}

TEST(SynthTest, DomainsChangeLookAndHeightNotStreet) {
  auto day = SynthScene::Generate(9, Tiny(SynthDomain::kDay));
  auto night = SynthScene::Generate(9, Tiny(SynthDomain::kNight));
  auto fog = SynthScene::Generate(9, Tiny(SynthDomain::kFog));
  Eigen::Matrix4d pd = day->WorldFromCam(3), pn = night->WorldFromCam(3), pf = fog->WorldFromCam(3);
  EXPECT_EQ(Eigen::Matrix3d(pd.topLeftCorner<3, 3>()), Eigen::Matrix3d(pn.topLeftCorner<3, 3>()));
  EXPECT_DOUBLE_EQ(pd(2, 3), pf(2, 3));
  EXPECT_GT(std::abs(pd(1, 3) - pf(1, 3)), 0.2) << "fog camera rides higher";
  EXPECT_GT(std::abs(pd(1, 3) - pn(1, 3)), 0.1) << "night camera rides lower";
  SynthFrame fd = day->Render(3), fn = night->Render(3), ff = fog->Render(3);
  EXPECT_GT(cv::mean(fd.rgb)[0], cv::mean(fn.rgb)[0] + 30) << "night is darker";
  cv::Scalar mean_d, std_d, mean_f, std_f;
  cv::meanStdDev(fd.rgb, mean_d, std_d);
  cv::meanStdDev(ff.rgb, mean_f, std_f);
  EXPECT_LT(std_f[1], std_d[1]) << "fog washes out contrast";
}

TEST(SynthTest, TruckIsTheSameStreetInDaylightFromAHigherCameraWithALongerLens) {
  for (uint64_t seed : {9u, 10u, 11u}) {
    auto day = SynthScene::Generate(seed, Tiny(SynthDomain::kDay));
    auto truck = SynthScene::Generate(seed, Tiny(SynthDomain::kTruck));
    Eigen::Matrix4d pd = day->WorldFromCam(3), pt = truck->WorldFromCam(3);
    EXPECT_DOUBLE_EQ(pd(2, 3), pt(2, 3)) << "the same path along the street";
    EXPECT_LT(pt(1, 3), -2.4) << "y down: the camera at least 2.4 m up";
    EXPECT_GT(pd(1, 3), -1.8);
    const double zoom = truck->intrinsics().fx / day->intrinsics().fx;
    EXPECT_GE(zoom, 1.35);
    EXPECT_LE(zoom, 1.6);
    EXPECT_DOUBLE_EQ(truck->intrinsics().cx, day->intrinsics().cx);
  }
  EXPECT_STREQ(SynthDomainName(*ParseSynthDomain("truck")), "truck");
}

TEST(SynthTest, HalfTheFrameRateIsTheSameDriveWithTwiceTheMotionBetweenFrames) {
  SynthOptions slow = Tiny();
  slow.fps = 5;
  SynthOptions fast = Tiny();
  fast.frames = 40;  // the same 4 s at 10 fps
  for (uint64_t seed : {9u, 10u}) {
    auto a = SynthScene::Generate(seed, slow);
    auto b = SynthScene::Generate(seed, fast);
    for (int k : {0, 3, 11, 19}) {
      EXPECT_LT((a->WorldFromCam(k) - b->WorldFromCam(2 * k)).norm(), 1e-6) << "seed " << seed << " frame " << k;
    }
    EXPECT_GT((a->WorldFromCam(10) - b->WorldFromCam(10)).norm(), 1.0);
  }
  SynthOptions none = Tiny();
  none.fps = 0;
  Status st = none.Validate();
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("--fps"), std::string::npos) << st.message();
}

TEST(SynthTest, EachStreetHasItsOwnRoadSurface) {
  SynthOptions o = Tiny();
  o.width = 128;
  o.height = 96;
  o.moving_cars = 0;
  synth::Scene a, other;
  synth::BuildScene(SynthSceneSeed(0, 0), o, &a);
  synth::BuildScene(SynthSceneSeed(0, 1), o, &other);
  EXPECT_NE(a.road_seed, other.road_seed);
  EXPECT_NE(a.dash_offset, other.dash_offset);
  EXPECT_NE(a.stop_offset, other.stop_offset);
  // Street a with the other street's road surface: the same geometry, an
  // image that differs on the road ahead and nowhere far above it.
  synth::Scene b = a;
  b.road_seed = other.road_seed;
  b.dash_offset = other.dash_offset;
  b.stop_offset = other.stop_offset;
  cv::Mat rgb_a, depth_a, rgb_b, depth_b;
  synth::RenderFrame(a, 3, &rgb_a, &depth_a);
  synth::RenderFrame(b, 3, &rgb_b, &depth_b);
  EXPECT_EQ(cv::norm(depth_a, depth_b, cv::NORM_INF), 0.0);
  const cv::Rect road_ahead(o.width / 4, o.height - 16, o.width / 2, 16);
  EXPECT_GT(cv::norm(rgb_a(road_ahead), rgb_b(road_ahead), cv::NORM_L1) / road_ahead.area(), 3.0);
  const cv::Rect top(0, 0, o.width, 8);
  EXPECT_EQ(cv::norm(rgb_a(top), rgb_b(top), cv::NORM_INF), 0.0);
}

TEST(SynthTest, DepthHasRoadNearAndSkyFar) {
  SynthOptions o = Tiny();
  auto s = SynthScene::Generate(1, o);
  SynthFrame f = s->Render(0);
  // Bottom centre looks at the road a few metres ahead; top centre mostly sky.
  float bottom = f.depth.at<float>(o.height - 1, o.width / 2);
  EXPECT_GT(bottom, 1.0f);
  EXPECT_LT(bottom, 12.0f);
  int sky = 0;
  for (int u = 0; u < o.width; ++u) sky += f.depth.at<float>(0, u) == 0;
  EXPECT_GT(sky, 0);
  EXPECT_LT(cv::countNonZero(f.depth), o.width * o.height);
  EXPECT_GT(cv::countNonZero(f.depth), o.width * o.height / 2);
}

TEST(SynthTest, WriteSetListsEverySegmentAndRefusesToClobber) {
  std::string out = TempDir("set");
  SynthOptions o = Tiny();
  o.frames = 3;
  o.threads = 2;
  auto set = WriteSynthSet(out, 3, o);
  ASSERT_TRUE(set.ok()) << set.status();
  ASSERT_EQ(set->size(), 3u);
  std::ifstream list(out + "/segments.txt");
  int lines = 0;
  for (std::string l; std::getline(list, l);) {
    if (l.empty() || l[0] == '#') continue;
    auto tab = l.find('\t');
    ASSERT_NE(tab, std::string::npos);
    EXPECT_EQ(l.substr(0, tab), (*set)[size_t(lines)].id);
    EXPECT_TRUE(std::filesystem::exists(l.substr(tab + 1) + "/meta.json"));
    ++lines;
  }
  EXPECT_EQ(lines, 3);
  auto again = WriteSynthSet(out, 3, o);
  ASSERT_FALSE(again.ok());
  EXPECT_EQ(again.status().code(), StatusCode::kAlreadyExists);
  o.overwrite = true;
  EXPECT_TRUE(WriteSynthSet(out, 1, o).ok());
  // No temporary folders left behind.
  for (const auto& e : std::filesystem::directory_iterator(out))
    EXPECT_EQ(e.path().string().find(".tmp-"), std::string::npos) << e.path();
}

TEST(SynthTest, OptionsValidate) {
  SynthOptions o;
  o.width = 4;
  EXPECT_FALSE(o.Validate().ok());
  o = SynthOptions();
  o.frames = 0;
  EXPECT_FALSE(o.Validate().ok());
  EXPECT_TRUE(SynthOptions().Validate().ok());
  EXPECT_FALSE(ParseSynthDomain("rain").ok());
  EXPECT_EQ(*ParseSynthDomain("fog"), SynthDomain::kFog);
}

}  // namespace
}  // namespace fleetcal::data
