// The procedural street and the camera path of one synthetic segment. All
// randomness comes from the scene seed, in a fixed order, so a seed always
// yields the same street; the domain's look comes from a separate stream so
// that changing the domain never moves a building.
#include <algorithm>
#include <cmath>
#include <utility>

#include <Eigen/Geometry>

#include "jobs/data/synth_internal.h"

namespace fleetcal::data::synth {
namespace {

constexpr float kPi = 3.14159265f;

Eigen::Vector3f Jitter(Rng& rng, const Eigen::Vector3f& c, float amount) {
  Eigen::Vector3f out;
  for (int k = 0; k < 3; ++k) out[k] = std::clamp(c[k] + float(rng.Uniform(-amount, amount)), 0.02f, 0.95f);
  return out;
}

Prim MakeBox(Material m, Eigen::Vector3f lo, Eigen::Vector3f hi, Eigen::Vector3f color, uint32_t seed) {
  Prim p;
  p.kind = Prim::kBox;
  p.material = m;
  p.lo = lo.cwiseMin(hi);
  p.hi = lo.cwiseMax(hi);
  p.color = color;
  p.tex_seed = seed;
  return p;
}

const Eigen::Vector3f kFacadeColors[] = {
    {0.62f, 0.36f, 0.28f}, {0.75f, 0.70f, 0.60f}, {0.55f, 0.55f, 0.57f}, {0.80f, 0.78f, 0.72f},
    {0.45f, 0.30f, 0.25f}, {0.70f, 0.60f, 0.45f}, {0.40f, 0.45f, 0.50f}, {0.85f, 0.80f, 0.65f}};
const Eigen::Vector3f kCarColors[] = {
    {0.85f, 0.85f, 0.85f}, {0.08f, 0.08f, 0.09f}, {0.55f, 0.05f, 0.05f}, {0.10f, 0.20f, 0.50f},
    {0.50f, 0.52f, 0.55f}, {0.75f, 0.65f, 0.20f}, {0.15f, 0.35f, 0.20f}, {0.30f, 0.30f, 0.32f}};

void AddCar(Scene* s, Rng& rng, float x_centre, float z_start, float length, float speed) {
  const Eigen::Vector3f color = Jitter(rng, kCarColors[rng.Int(0, 7)], 0.04f);
  const float half_w = float(rng.Uniform(0.85, 0.95));
  const float body_top = -float(rng.Uniform(0.95, 1.15));
  const float roof = body_top - float(rng.Uniform(0.4, 0.55));
  const uint32_t seed = uint32_t(rng.Uniform() * 4e9);
  Prim chassis = MakeBox(Material::kChassis, {x_centre - half_w + 0.1f, -0.3f, z_start + 0.4f},
                         {x_centre + half_w - 0.1f, -0.05f, z_start + length - 0.4f},
                         Eigen::Vector3f::Constant(0.04f), seed);
  Prim body = MakeBox(Material::kCarBody, {x_centre - half_w, body_top, z_start},
                      {x_centre + half_w, -0.3f, z_start + length}, color, seed);
  const float c0 = z_start + length * float(rng.Uniform(0.2, 0.3));
  const float c1 = z_start + length * float(rng.Uniform(0.7, 0.8));
  Prim cabin = MakeBox(Material::kCarGlass, {x_centre - half_w + 0.08f, roof, c0},
                       {x_centre + half_w - 0.08f, body_top, c1}, color, seed);
  for (Prim* p : {&chassis, &body, &cabin}) {
    p->speed = speed;
    s->prims.push_back(*p);
  }
}

void SetLighting(uint64_t scene_seed, SynthDomain domain, Scene* s) {
  Rng rng(scene_seed ^ 0x5DEECE66DULL ^ (uint64_t(domain) + 1) * 0x9E3779B97F4A7C15ULL);
  Lighting& l = s->light;
  const float az = float(rng.Uniform(-kPi, kPi));
  auto sun = [&](float elevation_deg) {
    float el = elevation_deg * kPi / 180;
    l.sun_dir = Eigen::Vector3f(std::cos(el) * std::sin(az), -std::sin(el), std::cos(el) * std::cos(az));
  };
  switch (domain) {
    case SynthDomain::kDay:
    case SynthDomain::kTruck:  // daylight; the rig differs (SetRig)
      sun(float(rng.Uniform(35, 65)));
      l.sun_color = Eigen::Vector3f(1.0f, 0.97f, 0.90f) * float(rng.Uniform(0.9, 1.1));
      l.ambient = {0.33f, 0.36f, 0.42f};
      l.sky_zenith = {0.25f, 0.45f, 0.85f};
      l.sky_horizon = {0.70f, 0.80f, 0.95f};
      l.fog_color = {0.75f, 0.82f, 0.92f};
      l.fog_density = 0.003f;
      l.exposure = float(rng.Uniform(0.95, 1.1));
      l.noise_sigma = 0.008f;
      s->cam_height = float(rng.Uniform(1.55, 1.70));
      break;
    case SynthDomain::kDusk:
      sun(float(rng.Uniform(3, 10)));
      l.sun_color = Eigen::Vector3f(1.0f, 0.55f, 0.30f) * float(rng.Uniform(0.7, 0.9));
      l.ambient = {0.16f, 0.13f, 0.16f};
      l.sky_zenith = {0.22f, 0.20f, 0.42f};
      l.sky_horizon = {0.95f, 0.52f, 0.30f};
      l.fog_color = {0.70f, 0.45f, 0.35f};
      l.fog_density = 0.008f;
      l.exposure = float(rng.Uniform(1.3, 1.6));
      l.noise_sigma = 0.02f;
      l.lamp = 0.4f;
      s->cam_height = float(rng.Uniform(1.40, 1.55));
      break;
    case SynthDomain::kNight:
      sun(float(rng.Uniform(30, 60)));  // the moon
      l.sun_color = {0.03f, 0.035f, 0.06f};
      l.ambient = {0.025f, 0.025f, 0.04f};
      l.sky_zenith = {0.005f, 0.008f, 0.02f};
      l.sky_horizon = {0.06f, 0.05f, 0.06f};
      l.fog_color = {0.04f, 0.035f, 0.04f};
      l.fog_density = 0.01f;
      l.exposure = float(rng.Uniform(1.2, 1.6));
      l.noise_sigma = 0.035f;
      l.headlight = 1.0f;
      l.lamp = 0.7f;
      l.lit_windows = 0.35f;
      s->cam_height = float(rng.Uniform(1.25, 1.40));
      break;
    case SynthDomain::kFog:
      sun(float(rng.Uniform(30, 60)));
      l.sun_color = Eigen::Vector3f::Constant(0.25f);
      l.ambient = {0.55f, 0.57f, 0.60f};
      l.sky_zenith = {0.74f, 0.75f, 0.77f};
      l.sky_horizon = {0.74f, 0.75f, 0.77f};
      l.fog_color = {0.74f, 0.75f, 0.77f};
      l.fog_density = float(rng.Uniform(0.03, 0.05));
      l.exposure = float(rng.Uniform(0.9, 1.0));
      l.noise_sigma = 0.012f;
      s->cam_height = float(rng.Uniform(1.95, 2.25));
      break;
  }
}

}  // namespace

Eigen::Vector3f Prim::BoxLo() const {
  if (kind == kBox) return lo;
  if (kind == kCylinder) return {lo.x() - hi.x(), lo.y(), lo.z() - hi.x()};
  return lo - Eigen::Vector3f::Constant(hi.x());
}
Eigen::Vector3f Prim::BoxHi() const {
  if (kind == kBox) return hi;
  if (kind == kCylinder) return {lo.x() + hi.x(), hi.y(), lo.z() + hi.x()};
  return lo + Eigen::Vector3f::Constant(hi.x());
}

Eigen::Matrix4d Scene::WorldFromCam(int frame) const {
  const double t = frame / options.fps;
  // v(t) = speed + speed_amp sin(0.25 t): integrate for the distance travelled.
  const double z = speed * t + speed_amp / 0.25 * (1 - std::cos(0.25 * t));
  const double x = lane_x + sway_amp * std::sin(sway_freq * t + sway_phase);
  const double y = -cam_height + 0.01 * std::sin(3.1 * t + pitch_phase);
  const double yaw = yaw_amp * std::sin(yaw_freq * t + yaw_phase);
  const double pitch = pitch_bias + pitch_amp * std::sin(pitch_freq * t + pitch_phase);
  // Yaw about the world's down axis, then pitch about the camera's x axis.
  Eigen::Matrix3d r = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()) *
                       Eigen::AngleAxisd(pitch, Eigen::Vector3d::UnitX())).toRotationMatrix();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = r;
  m.topRightCorner<3, 1>() = Eigen::Vector3d(x, y, z);
  return m;
}

// Sidewalk slab on one side (-1 left, +1 right): its top is the pavement,
// its road-facing side the kerb.
void AddSidewalk(Rng& rng, int side, float z_begin, float z_end, Scene* s) {
  const float x0 = side * s->road_half, x1 = side * (s->road_half + s->sidewalk + 30);
  s->prims.push_back(MakeBox(Material::kSidewalk, {x0, -s->kerb, z_begin - 50}, {x1, 0.0f, z_end + 50},
                             Eigen::Vector3f(0.62f, 0.60f, 0.57f), uint32_t(rng.Uniform() * 4e9)));
}

// How far along the street (world z) the scenery reaches: from behind the
// first frame's camera to well past where the last frame looks.
std::pair<float, float> SceneryExtent(const Scene& s) {
  const float duration = float(s.options.frames / s.options.fps);
  return {-40.0f, (s.speed + s.speed_amp) * duration + 160};
}

void AddStreet(Rng& rng, Scene* s);
void AddClutter(uint64_t scene_seed, Scene* s);

void SetRoadSurface(uint64_t scene_seed, Scene* s) {
  // Its own stream, so that the street's geometry and camera path stay those
  // its seed always gave.
  Rng rng(scene_seed ^ 0x524F4144ULL);
  s->road_seed = uint32_t(rng.Uniform() * 4e9);
  s->dash_offset = float(rng.Uniform(0, 9));
  s->stop_offset = float(rng.Uniform(0, 47));
}

void SetRig(uint64_t scene_seed, SynthDomain domain, Scene* s) {
  if (domain != SynthDomain::kTruck) return;
  // A truck's camera: mounted higher, with a longer lens (a narrower field of
  // view) than any car of the pretraining set (focal 0.80-1.15 x width).
  Rng rng(scene_seed ^ 0x7275636BULL);
  s->cam_height = float(rng.Uniform(2.5, 2.9));
  const double zoom = rng.Uniform(1.35, 1.6);
  s->intrinsics.fx *= zoom;
  s->intrinsics.fy *= zoom;
}

void BuildScene(uint64_t scene_seed, const SynthOptions& options, Scene* s) {
  s->seed = scene_seed;
  s->options = options;
  Rng rng(scene_seed);
  const float w = float(options.width), h = float(options.height);
  const double f = w * rng.Uniform(0.80, 1.15);
  s->intrinsics = {f, f, (w - 1) / 2 + w * rng.Uniform(-0.02, 0.02), (h - 1) / 2 + h * rng.Uniform(-0.02, 0.02)};
  s->road_half = float(rng.Uniform(5.0, 7.5));
  s->sidewalk = float(rng.Uniform(2.0, 4.0));
  s->kerb = float(rng.Uniform(0.12, 0.18));
  s->parking = 2.2f;
  s->lane_x = (s->road_half - s->parking) * 0.5f;
  s->speed = float(rng.Uniform(5.0, 15.0));
  s->speed_amp = float(rng.Uniform(0.2, 1.0));
  s->yaw_amp = float(rng.Uniform(0.01, 0.04));
  s->yaw_freq = float(rng.Uniform(0.2, 0.6));
  s->yaw_phase = float(rng.Uniform(0, 2 * kPi));
  s->pitch_bias = float(rng.Uniform(-0.02, 0.02));
  s->pitch_amp = float(rng.Uniform(0.003, 0.012));
  s->pitch_freq = float(rng.Uniform(0.4, 1.0));
  s->pitch_phase = float(rng.Uniform(0, 2 * kPi));
  s->sway_amp = float(rng.Uniform(0.05, 0.3));
  s->sway_freq = float(rng.Uniform(0.2, 0.5));
  s->sway_phase = float(rng.Uniform(0, 2 * kPi));

  if (options.scenery == SynthScenery::kClutter) {
    AddClutter(scene_seed, s);
  } else {
    AddStreet(rng, s);
  }
  SetRoadSurface(scene_seed, s);
  SetLighting(scene_seed, options.domain, s);
  SetRig(scene_seed, options.domain, s);
}

void AddStreet(Rng& rng, Scene* s) {
  const SynthOptions& options = s->options;
  const float duration = float(options.frames / options.fps);
  const auto [z_begin, z_end] = SceneryExtent(*s);
  const float kerb_x = s->road_half, facade_x = s->road_half + s->sidewalk;

  for (int side = -1; side <= 1; side += 2) {
    AddSidewalk(rng, side, z_begin, z_end, s);
    // Buildings, with the odd alley between them.
    for (float z = z_begin; z < z_end;) {
      if (rng.Chance(0.15)) { z += float(rng.Uniform(3, 8)); continue; }
      float len = float(rng.Uniform(8, 30));
      float height = rng.Chance(0.2) ? float(rng.Uniform(20, 35)) : float(rng.Uniform(5, 18));
      float setback = rng.Chance(0.5) ? 0.0f : float(rng.Uniform(0.2, 1.5));
      float depth = float(rng.Uniform(8, 15));
      Prim b = MakeBox(Material::kFacade, {side * (facade_x + setback), -height, z},
                       {side * (facade_x + setback + depth), 0.0f, z + len},
                       Jitter(rng, kFacadeColors[rng.Int(0, 7)], 0.06f), uint32_t(rng.Uniform() * 4e9));
      b.param[0] = float(rng.Uniform(2.0, 3.5));   // window spacing along the street
      b.param[1] = float(rng.Uniform(2.8, 3.6));   // floor height
      b.param[2] = float(rng.Uniform(0.35, 0.7));  // window width fraction
      b.param[3] = rng.Chance(0.5) ? 1.0f : 0.0f;  // shop front on the ground floor
      s->prims.push_back(b);
      z += len;
    }
    // Parked cars in the parking strip.
    for (float z = z_begin + float(rng.Uniform(0, 5)); z < z_end;) {
      float len = float(rng.Uniform(4.0, 4.8));
      if (rng.Chance(0.55)) AddCar(s, rng, side * (s->road_half - s->parking * 0.5f), z, len, 0);
      z += len + float(rng.Uniform(0.8, 3.0));
    }
    // Lamp poles at the kerb, the lamp head over the road.
    for (float z = z_begin + float(rng.Uniform(0, 10)); z < z_end; z += float(rng.Uniform(20, 35))) {
      Prim pole;
      pole.kind = Prim::kCylinder;
      pole.material = Material::kPole;
      float pole_h = float(rng.Uniform(6, 8));
      pole.lo = {side * (kerb_x + 0.35f), -pole_h, z};
      pole.hi = {float(rng.Uniform(0.08, 0.12)), -s->kerb, 0};
      pole.color = {0.35f, 0.36f, 0.38f};
      s->prims.push_back(pole);
      float head_x0 = side * (kerb_x + 0.35f), head_x1 = side * (kerb_x - 1.2f);
      s->prims.push_back(MakeBox(Material::kLamp, {head_x0, -pole_h - 0.15f, z - 0.25f},
                                 {head_x1, -pole_h + 0.05f, z + 0.25f}, {0.3f, 0.3f, 0.3f}, 0));
      s->lamps.emplace_back((head_x0 + head_x1) / 2, -pole_h + 0.2f, z);
    }
    // Trees in the sidewalk, between the poles.
    for (float z = z_begin + float(rng.Uniform(0, 8)); z < z_end; z += float(rng.Uniform(8, 18))) {
      if (!rng.Chance(0.7)) continue;
      float x = side * (kerb_x + std::min(1.2f, s->sidewalk * 0.45f));
      Prim trunk;
      trunk.kind = Prim::kCylinder;
      trunk.material = Material::kTrunk;
      float trunk_h = float(rng.Uniform(2.0, 3.0));
      trunk.lo = {x, -trunk_h - 0.5f, z};
      trunk.hi = {float(rng.Uniform(0.12, 0.2)), -s->kerb, 0};
      trunk.color = {0.30f, 0.22f, 0.15f};
      trunk.tex_seed = uint32_t(rng.Uniform() * 4e9);
      s->prims.push_back(trunk);
      Prim crown;
      crown.kind = Prim::kSphere;
      crown.material = Material::kFoliage;
      float r = float(rng.Uniform(1.3, 2.2));
      crown.lo = {x, -trunk_h - r * 0.8f, z};
      crown.hi = {r, 0, 0};
      crown.color = Jitter(rng, {0.20f, 0.38f, 0.12f}, 0.05f);
      crown.tex_seed = uint32_t(rng.Uniform() * 4e9);
      s->prims.push_back(crown);
    }
  }
  // A few moving cars: oncoming ones meet the camera mid-segment, others drive
  // ahead in its lane a little faster or slower.
  int moving = options.moving_cars >= 0 ? options.moving_cars : rng.Int(0, 2);
  for (int k = 0; k < moving; ++k) {
    float len = float(rng.Uniform(4.0, 4.8));
    if (rng.Chance(0.6)) {
      float v = -float(rng.Uniform(7, 13));
      float t_meet = float(rng.Uniform(0.3, 0.9)) * duration;
      float z0 = s->speed * t_meet - v * t_meet;
      AddCar(s, rng, -s->lane_x, z0, len, v);
    } else {
      float v = s->speed + float(rng.Uniform(-1.5, 2.5));
      AddCar(s, rng, s->lane_x, float(rng.Uniform(15, 35)), len, v);
    }
  }
}

void AddClutter(uint64_t scene_seed, Scene* s) {
  // Its own stream: the camera path and intrinsics drawn before stay those of
  // the street with the same seed, and the clutter never shifts them.
  Rng rng(scene_seed ^ 0xC1077E4ULL);
  // A livelier path than a street's: lane changes and turns, so that the
  // pairs' motion is not always straight ahead.
  s->yaw_amp = float(rng.Uniform(0.02, 0.12));
  s->sway_amp = float(rng.Uniform(0.1, 1.0));
  const auto [z_begin, z_end] = SceneryExtent(*s);
  for (int side = -1; side <= 1; side += 2) AddSidewalk(rng, side, z_begin, z_end, s);
  // The camera's corridor: its lane plus its sway, up to above its height.
  const float corridor = 1.8f + s->sway_amp;
  const float log_lo = std::log(0.3f), log_hi = std::log(8.0f);
  for (float z = z_begin; z < z_end; z += float(rng.Uniform(0.4, 2.0))) {
    Prim p;
    const float size = std::exp(float(rng.Uniform(log_lo, log_hi)));
    const double kind = rng.Uniform();
    p.kind = kind < 0.55 ? Prim::kBox : kind < 0.8 ? Prim::kSphere : Prim::kCylinder;
    p.material = Material::kPatterned;
    p.color = Jitter(rng, {0.5f, 0.5f, 0.5f}, 0.45f);
    const Eigen::Vector3f second = Jitter(rng, {0.5f, 0.5f, 0.5f}, 0.45f);
    p.param[0] = std::exp(float(rng.Uniform(std::log(0.5), std::log(6.0))));
    p.param[1] = second.x();
    p.param[2] = second.y();
    p.param[3] = second.z();
    p.tex_seed = uint32_t(rng.Uniform() * 4e9);
    const float half = size / 2;
    // Beside the corridor at any distance out to 30 m, or one in five over it.
    const bool overhead = rng.Chance(0.2);
    float cx = 0, top = 0;
    if (overhead) {
      cx = s->lane_x + float(rng.Uniform(-4, 4));
      top = -s->cam_height - 1.5f - size - float(rng.Uniform(0, 6));
    } else {
      const float side = rng.Chance(0.5) ? 1.f : -1.f;
      cx = s->lane_x + side * (corridor + half + float(rng.Uniform(0, 28)));
      top = -size - float(rng.Chance(0.5) ? 0.0 : rng.Uniform(0, 8));  // standing or floating
    }
    const float cy = top + half;
    if (p.kind == Prim::kBox) {
      const Eigen::Vector3f ext(half * float(rng.Uniform(0.5, 1.5)), half, half * float(rng.Uniform(0.5, 1.5)));
      p.lo = Eigen::Vector3f(cx, cy, z) - ext;
      p.hi = Eigen::Vector3f(cx, cy, z) + ext;
      if (!overhead) {  // keep the corridor clear whatever the stretch
        const float near = s->lane_x + (cx > s->lane_x ? corridor : -corridor);
        if (cx > s->lane_x) p.lo.x() = std::max(p.lo.x(), near);
        else p.hi.x() = std::min(p.hi.x(), near);
      }
    } else if (p.kind == Prim::kSphere) {
      p.lo = {cx, cy, z};
      p.hi = {half, 0, 0};
    } else {  // a column from its top down to the ground or to its length
      p.lo = {cx, top, z};
      p.hi = {half * 0.5f, overhead ? top + size : 0.0f, 0};
    }
    s->prims.push_back(p);
  }
}

}  // namespace fleetcal::data::synth
