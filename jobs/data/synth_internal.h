// Internals of the synthetic generator shared by its scene builder, renderer
// and writer. World frame: x right of the street, y down (gravity), z along the
// street; the road surface is the plane y = 0. These are OpenCV axes, so a
// camera looking down the street has a near-identity world_from_cam.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <Eigen/Core>

#include "jobs/data/synth.h"

namespace fleetcal::data::synth {

enum class Material : uint8_t {
  kSidewalk, kFacade, kCarBody, kCarGlass, kChassis, kPole, kLamp, kTrunk, kFoliage,
  kPatterned  // clutter: two-colour noise at param[0] cycles per metre, second colour param[1..3]
};

struct Prim {
  enum Kind : uint8_t { kBox, kCylinder, kSphere } kind = kBox;
  Material material = Material::kFacade;
  // Box: lo/hi corners. Cylinder (vertical axis): centre x,z in lo, radius in
  // hi.x, y range [lo.y, hi.y]. Sphere: centre lo, radius hi.x.
  Eigen::Vector3f lo = Eigen::Vector3f::Zero();
  Eigen::Vector3f hi = Eigen::Vector3f::Zero();
  Eigen::Vector3f color = Eigen::Vector3f::Constant(0.5f);
  float param[4] = {0, 0, 0, 0};  // material-specific (window grid of facades)
  uint32_t tex_seed = 0;
  float speed = 0;  // m/s along +z (moving cars)

  Eigen::Vector3f BoxLo() const;  // world AABB
  Eigen::Vector3f BoxHi() const;
};

struct Lighting {
  Eigen::Vector3f sun_dir = Eigen::Vector3f(0, -1, 0);  // towards the sun
  Eigen::Vector3f sun_color = Eigen::Vector3f::Ones();
  Eigen::Vector3f ambient = Eigen::Vector3f::Constant(0.3f);
  Eigen::Vector3f sky_zenith = Eigen::Vector3f(0.3f, 0.5f, 0.9f);
  Eigen::Vector3f sky_horizon = Eigen::Vector3f(0.7f, 0.8f, 0.95f);
  Eigen::Vector3f fog_color = Eigen::Vector3f::Constant(0.7f);
  float fog_density = 0.002f;   // per metre of ray length
  float exposure = 1.0f;
  float noise_sigma = 0.01f;    // in linear [0, 1] units before gamma
  float headlight = 0.0f;       // camera-mounted light (night)
  float lamp = 0.0f;            // street lamps at pole tops (night, dusk)
  float lit_windows = 0.0f;     // fraction of windows lit (night)
};

struct Scene {
  uint64_t seed = 0;
  SynthOptions options;
  Intrinsics intrinsics;
  float road_half = 6;       // half width of the carriageway
  float sidewalk = 3;        // sidewalk width beyond the kerb
  float kerb = 0.15f;        // kerb height
  float lane_x = 2;          // camera lane centre
  float parking = 2.2f;      // parking strip width at each edge
  // The road's own markings and asphalt, per street: where its dashes and stop
  // lines fall and the seed of its texture. Anchored to the world instead,
  // every street would share one road, and a model trained on their first
  // stretches reads its position off the asphalt rather than measuring how
  // far it moved (docs/STUDY.md).
  uint32_t road_seed = 0;
  float dash_offset = 0;  // metres, [0, 9): the centre dashes' phase
  float stop_offset = 0;  // metres, [0, 47): the stop lines' phase
  std::vector<Prim> prims;
  std::vector<Eigen::Vector3f> lamps;  // lamp positions
  Lighting light;
  // Camera path parameters.
  float cam_height = 1.6f, speed = 10, speed_amp = 0.5f;
  float yaw_amp = 0.03f, yaw_freq = 0.4f, yaw_phase = 0;
  float pitch_bias = 0, pitch_amp = 0.01f, pitch_freq = 0.7f, pitch_phase = 0;
  float sway_amp = 0.2f, sway_freq = 0.3f, sway_phase = 0;

  Eigen::Matrix4d WorldFromCam(int frame) const;
};

// Deterministic across platforms: raw mt19937_64 output, no std distributions.
class Rng {
 public:
  explicit Rng(uint64_t seed) : gen_(seed) {}
  double Uniform() { return double(gen_() >> 11) * (1.0 / 9007199254740992.0); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  int Int(int lo, int hi) { return lo + int(gen_() % uint64_t(hi - lo + 1)); }  // [lo, hi]
  bool Chance(double p) { return Uniform() < p; }

 private:
  std::mt19937_64 gen_;
};

inline uint32_t Hash(uint32_t x) {
  x ^= x >> 16; x *= 0x7feb352dU; x ^= x >> 15; x *= 0x846ca68bU; x ^= x >> 16;
  return x;
}
inline uint32_t Hash3(int32_t a, int32_t b, int32_t c, uint32_t s) {
  return Hash(uint32_t(a) * 0x9E3779B1U ^ Hash(uint32_t(b) * 0x85EBCA77U ^ Hash(uint32_t(c) ^ s)));
}
inline float HashF(int32_t a, int32_t b, int32_t c, uint32_t s) {
  return float(Hash3(a, b, c, s) & 0xFFFFFF) * (1.0f / 16777216.0f);
}

void BuildScene(uint64_t scene_seed, const SynthOptions& options, Scene* scene);
// Renders frame `frame` into rgb (CV_8UC3, RGB) and depth (CV_32F, metres).
void RenderFrame(const Scene& scene, int frame, cv::Mat* rgb, cv::Mat* depth);

}  // namespace fleetcal::data::synth
