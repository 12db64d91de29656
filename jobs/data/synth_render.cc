// Ray casting of a synthetic street. Rays go through pixel centres (u, v) along
// K^-1 (u, v, 1) rotated into the world, so the hit parameter t is the z-depth
// of the hit in the camera, exactly what depth/NNNNNN.png stores. Per frame the
// primitives in view are binned into 16x16 pixel tiles by their projected
// bounding boxes, so a ray tests only the few that can cover its tile.
#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "jobs/data/synth_internal.h"

namespace fleetcal::data::synth {
namespace {

using Eigen::Vector3f;
constexpr int kTile = 16;
constexpr float kNear = 0.05f;
constexpr float kFar = 250.0f;

struct Hit {
  float t = kFar;
  int prim = -1;  // -1 road surface when t < kFar, else sky
  Vector3f normal = Vector3f(0, -1, 0);
};

float Frac(float x) { return x - std::floor(x); }

float ValueNoise(float x, float y, uint32_t s) {
  int xi = int(std::floor(x)), yi = int(std::floor(y));
  float fx = x - float(xi), fy = y - float(yi);
  fx = fx * fx * (3 - 2 * fx);
  fy = fy * fy * (3 - 2 * fy);
  float a = HashF(xi, yi, 0, s), b = HashF(xi + 1, yi, 0, s);
  float c = HashF(xi, yi + 1, 0, s), d = HashF(xi + 1, yi + 1, 0, s);
  return (a + (b - a) * fx) + ((c + (d - c) * fx) - (a + (b - a) * fx)) * fy;
}

void IntersectPrim(const Prim& p, float dz, const Vector3f& o, const Vector3f& d,
                   const Vector3f& inv, int index, Hit* hit) {
  if (p.kind == Prim::kBox) {
    float tmin = kNear, tmax = hit->t;
    int axis = -1;
    float sign = 0;
    for (int k = 0; k < 3; ++k) {
      float lo = p.lo[k] + (k == 2 ? dz : 0), hi = p.hi[k] + (k == 2 ? dz : 0);
      float t0 = (lo - o[k]) * inv[k], t1 = (hi - o[k]) * inv[k];
      float s = -1;
      if (t0 > t1) { std::swap(t0, t1); s = 1; }
      if (t0 > tmin) { tmin = t0; axis = k; sign = s; }
      tmax = std::min(tmax, t1);
      if (tmin > tmax) return;
    }
    if (axis < 0) return;  // origin inside the box
    hit->t = tmin;
    hit->prim = index;
    hit->normal = Vector3f::Zero();
    hit->normal[axis] = sign;
    return;
  }
  if (p.kind == Prim::kCylinder) {
    float ox = o.x() - p.lo.x(), oz = o.z() - (p.lo.z() + dz);
    float a = d.x() * d.x() + d.z() * d.z();
    float b = ox * d.x() + oz * d.z();
    float c = ox * ox + oz * oz - p.hi.x() * p.hi.x();
    float disc = b * b - a * c;
    if (disc < 0 || a < 1e-12f) return;
    float t = (-b - std::sqrt(disc)) / a;
    if (t <= kNear || t >= hit->t) return;
    float y = o.y() + t * d.y();
    if (y < p.lo.y() || y > p.hi.y()) return;
    hit->t = t;
    hit->prim = index;
    hit->normal = Vector3f(ox + t * d.x(), 0, oz + t * d.z()) / p.hi.x();
    return;
  }
  Vector3f oc = o - Vector3f(p.lo.x(), p.lo.y(), p.lo.z() + dz);
  float a = d.squaredNorm(), b = oc.dot(d), c = oc.squaredNorm() - p.hi.x() * p.hi.x();
  float disc = b * b - a * c;
  if (disc < 0) return;
  float t = (-b - std::sqrt(disc)) / a;
  if (t <= kNear || t >= hit->t) return;
  hit->t = t;
  hit->prim = index;
  hit->normal = (oc + t * d) / p.hi.x();
}

// Albedo, emission and (possibly perturbed) normal at a hit.
struct Surface {
  Vector3f albedo = Vector3f::Constant(0.5f);
  Vector3f emit = Vector3f::Zero();
};

Surface ShadeRoad(const Scene& s, const Vector3f& p) {
  Surface out;
  float ax = std::abs(p.x());
  float g = 0.20f + 0.07f * ValueNoise(p.x() * 0.7f, p.z() * 0.7f, s.road_seed) +
            0.06f * (HashF(int(std::floor(p.x() * 25)), int(std::floor(p.z() * 25)), 0, s.road_seed ^ 7) - 0.5f);
  if (ax < 0.075f && Frac((p.z() + s.dash_offset) / 9.0f) < 0.35f) g = 0.72f;  // centre dashes
  if (std::abs(ax - (s.road_half - s.parking)) < 0.07f) g = 0.68f;              // parking line
  if (ax > s.road_half - 0.3f) g *= 0.8f;                                        // gutter
  if (Frac((p.z() + s.stop_offset) / 47.0f) < 0.02f && ax < s.road_half - s.parking) g = 0.7f;  // stop lines
  out.albedo = Vector3f(g, g, g * 1.02f);
  if (ax < 0.075f) out.albedo = out.albedo.cwiseProduct(Vector3f(1.0f, 0.95f, 0.7f));
  return out;
}

Surface ShadePrim(const Scene& s, const Prim& p, float dz, const Vector3f& x, const Vector3f& n, float t_sec) {
  Surface out;
  const Lighting& l = s.light;
  switch (p.material) {
    case Material::kSidewalk: {
      if (n.y() < -0.5f) {  // pavement tiles
        float u = x.x() / 0.6f, v = x.z() / 0.6f;
        int iu = int(std::floor(u)), iv = int(std::floor(v));
        bool grout = Frac(u) < 0.05f || Frac(v) < 0.05f;
        float g = grout ? 0.33f : 0.50f + 0.14f * HashF(iu, iv, 0, p.tex_seed);
        g += 0.04f * (HashF(int(std::floor(x.x() * 30)), int(std::floor(x.z() * 30)), 1, p.tex_seed) - 0.5f);
        out.albedo = p.color.cwiseProduct(Vector3f::Constant(g / 0.6f));
      } else {  // kerb stones
        float g = 0.62f + 0.1f * HashF(int(std::floor(x.z() / 0.9f)), 0, 2, p.tex_seed);
        out.albedo = Vector3f::Constant(g);
      }
      break;
    }
    case Material::kFacade: {
      float grime = 0.85f + 0.2f * ValueNoise(x.z() * 0.3f, x.y() * 0.3f, p.tex_seed);
      Vector3f wall = p.color * grime;
      if (std::abs(n.x()) > 0.5f) {
        float u = x.z() - p.lo.z(), v = -x.y();
        float fu = u / p.param[0], fv = v / p.param[1];
        int iu = int(std::floor(fu)), iv = int(std::floor(fv));
        float su = Frac(fu), sv = Frac(fv);
        float half = p.param[2] * 0.5f;
        bool shop = iv == 0 && p.param[3] > 0;
        bool window = shop ? (sv > 0.08f && sv < 0.85f && std::abs(su - 0.5f) < 0.45f)
                           : (sv > 0.3f && sv < 0.78f && std::abs(su - 0.5f) < half);
        bool edge_u = u < 0.4f || u > (p.hi.z() - p.lo.z()) - 0.4f;
        if (window && !edge_u) {
          float r = HashF(iu, iv, 3, p.tex_seed);
          float frame_u = std::abs(std::abs(su - 0.5f) - (shop ? 0.45f : half)) * p.param[0];
          if (frame_u < 0.06f) {
            out.albedo = Vector3f::Constant(0.75f);
          } else {
            out.albedo = Vector3f(0.06f, 0.08f, 0.11f) + l.sky_horizon * (0.08f + 0.12f * r);
            if (r < l.lit_windows) out.emit = Vector3f(1.0f, 0.78f, 0.45f) * (0.35f + 0.4f * r);
          }
        } else {
          // Brick courses: staggered 0.25 x 0.075 m cells.
          int row = int(std::floor(v / 0.075f));
          int col = int(std::floor(u / 0.25f + 0.5f * float(row & 1)));
          float b = 0.9f + 0.18f * HashF(col, row, 4, p.tex_seed);
          if (sv < 0.04f) b *= 0.75f;  // cornice at each floor
          out.albedo = wall * b;
        }
      } else {
        out.albedo = wall * (0.85f + 0.1f * HashF(int(x.y() * 4), int(x.z() * 4), 5, p.tex_seed));
      }
      break;
    }
    case Material::kCarBody: {
      out.albedo = p.color;
      float mid_x = (p.lo.x() + p.hi.x()) * 0.5f, half_w = (p.hi.x() - p.lo.x()) * 0.5f;
      if (std::abs(n.z()) > 0.5f) {
        bool light = std::abs(x.x() - mid_x) > half_w - 0.35f && x.y() < p.lo.y() + 0.35f && x.y() > p.lo.y() + 0.12f;
        bool front = (n.z() > 0) == (p.speed >= 0);
        if (light) {
          out.albedo = front ? Vector3f(0.9f, 0.9f, 0.85f) : Vector3f(0.7f, 0.05f, 0.05f);
          if (l.headlight > 0) out.emit = front ? Vector3f(1.5f, 1.4f, 1.2f) : Vector3f(0.8f, 0.05f, 0.03f);
        }
        if (std::abs(x.y() - (p.hi.y() - 0.25f)) < 0.1f && std::abs(x.x() - mid_x) < 0.3f)
          out.albedo = Vector3f(0.85f, 0.85f, 0.8f);  // number plate
      } else if (x.y() > p.hi.y() - 0.12f) {
        out.albedo = Vector3f::Constant(0.06f);  // sill
      }
      break;
    }
    case Material::kCarGlass:
      out.albedo = n.y() < -0.5f ? p.color : Vector3f(0.05f, 0.06f, 0.08f) + l.sky_zenith * 0.2f;
      break;
    case Material::kChassis:
      out.albedo = Vector3f::Constant(0.04f);
      break;
    case Material::kPole:
      out.albedo = p.color * (0.85f + 0.2f * HashF(int(std::floor(x.y() * 2)), 0, 6, p.tex_seed));
      break;
    case Material::kLamp:
      out.albedo = p.color;
      if (n.y() > 0.5f && l.lamp > 0) out.emit = Vector3f(1.0f, 0.85f, 0.6f) * (2.0f * l.lamp);
      break;
    case Material::kTrunk: {
      float ang = std::atan2(x.z() - p.lo.z() - dz, x.x() - p.lo.x());
      out.albedo = p.color * (0.6f + 0.6f * HashF(int(std::floor(ang * 4)), int(std::floor(x.y() * 12)), 8, p.tex_seed));
      break;
    }
    case Material::kFoliage: {
      int a = int(std::floor(x.x() * 6)), b = int(std::floor(x.y() * 6)), c = int(std::floor(x.z() * 6));
      float h = HashF(a, b, c, p.tex_seed);
      out.albedo = p.color * (0.45f + 0.9f * h);
      break;
    }
    case Material::kPatterned: {
      // Noise on the two axes of the face (a sphere's dominant ones), at a
      // per-object scale, blending two colours: texture to match between
      // views, and no regular pattern whose size would tell the distance.
      const Vector3f q = x * p.param[0];
      float a = q.x(), b = q.y();
      if (std::abs(n.x()) > 0.5f) a = q.z();
      else if (std::abs(n.y()) > 0.5f) b = q.z();
      const float m = 0.6f * ValueNoise(a, b, p.tex_seed) + 0.4f * ValueNoise(a * 3.7f, b * 3.7f, p.tex_seed + 1);
      const Vector3f second(p.param[1], p.param[2], p.param[3]);
      out.albedo = p.color + (second - p.color) * std::clamp((m - 0.5f) * 2.5f + 0.5f, 0.0f, 1.0f);
      break;
    }
  }
  (void)t_sec;
  return out;
}

Vector3f Light(const Scene& s, const Surface& surf, const Vector3f& x, Vector3f n,
               const Vector3f& cam, const Vector3f& fwd) {
  const Lighting& l = s.light;
  float up = std::max(0.0f, -n.y());
  Vector3f c = l.ambient * (0.65f + 0.35f * up) + l.sun_color * std::max(0.0f, n.dot(l.sun_dir));
  if (l.headlight > 0) {
    Vector3f to_cam = cam - x;
    float d2 = to_cam.squaredNorm();
    Vector3f dir = to_cam / std::sqrt(d2);
    float cone = std::max(0.0f, -dir.dot(fwd));
    cone = cone * cone * cone * cone;
    c += Vector3f(1.0f, 0.95f, 0.85f) * (l.headlight * 60.0f * cone * std::max(0.0f, n.dot(dir)) / (d2 + 20.0f));
  }
  if (l.lamp > 0) {
    for (const auto& lamp : s.lamps) {
      Vector3f to = lamp - x;
      if (std::abs(to.z()) > 30) continue;
      float d2 = to.squaredNorm();
      float ndl = n.dot(to) / std::sqrt(d2);
      if (ndl > 0) c += Vector3f(1.0f, 0.8f, 0.5f) * (l.lamp * 25.0f * ndl / (d2 + 4.0f));
    }
  }
  return surf.albedo.cwiseProduct(c) + surf.emit;
}

}  // namespace

void RenderFrame(const Scene& s, int frame, cv::Mat* rgb_out, cv::Mat* depth_out) {
  const int W = s.options.width, H = s.options.height;
  const float t_sec = float(frame / s.options.fps);
  const Eigen::Matrix4d pose = s.WorldFromCam(frame);
  const Eigen::Matrix3f R = pose.topLeftCorner<3, 3>().cast<float>();
  const Vector3f C = pose.topRightCorner<3, 1>().cast<float>();
  const Vector3f fwd = R.col(2);
  const float fx = float(s.intrinsics.fx), fy = float(s.intrinsics.fy);
  const float cx = float(s.intrinsics.cx), cy = float(s.intrinsics.cy);
  const Lighting& l = s.light;

  // Bin visible primitives into tiles by their projected bounding boxes.
  const int tiles_x = (W + kTile - 1) / kTile, tiles_y = (H + kTile - 1) / kTile;
  std::vector<std::vector<int>> bins(size_t(tiles_x * tiles_y));
  const Eigen::Matrix3f Rt = R.transpose();
  for (int i = 0; i < int(s.prims.size()); ++i) {
    const Prim& p = s.prims[size_t(i)];
    float dz = p.speed * t_sec;
    Vector3f lo = p.BoxLo(), hi = p.BoxHi();
    lo.z() += dz;
    hi.z() += dz;
    if (hi.z() < C.z() - 10 || lo.z() > C.z() + kFar) continue;
    float u0 = 1e9f, v0 = 1e9f, u1 = -1e9f, v1 = -1e9f;
    bool behind = false, all_behind = true;
    for (int k = 0; k < 8; ++k) {
      Vector3f corner((k & 1) ? hi.x() : lo.x(), (k & 2) ? hi.y() : lo.y(), (k & 4) ? hi.z() : lo.z());
      Vector3f q = Rt * (corner - C);
      if (q.z() < kNear) { behind = true; continue; }
      all_behind = false;
      float u = fx * q.x() / q.z() + cx, v = fy * q.y() / q.z() + cy;
      u0 = std::min(u0, u); u1 = std::max(u1, u);
      v0 = std::min(v0, v); v1 = std::max(v1, v);
    }
    if (all_behind) continue;
    int tx0 = 0, tx1 = tiles_x - 1, ty0 = 0, ty1 = tiles_y - 1;
    if (!behind) {
      tx0 = std::max(0, int(std::floor(u0 - 1)) / kTile);
      ty0 = std::max(0, int(std::floor(v0 - 1)) / kTile);
      tx1 = std::min(tiles_x - 1, int(std::floor(u1 + 1)) / kTile);
      ty1 = std::min(tiles_y - 1, int(std::floor(v1 + 1)) / kTile);
      if (u1 < -1 || v1 < -1 || u0 > W || v0 > H) continue;
    }
    for (int ty = ty0; ty <= ty1; ++ty)
      for (int tx = tx0; tx <= tx1; ++tx) bins[size_t(ty * tiles_x + tx)].push_back(i);
  }

  cv::Mat rgb(H, W, CV_32FC3), depth(H, W, CV_32F);
  for (int ty = 0; ty < tiles_y; ++ty) {
    for (int tx = 0; tx < tiles_x; ++tx) {
      const auto& bin = bins[size_t(ty * tiles_x + tx)];
      for (int v = ty * kTile; v < std::min(H, (ty + 1) * kTile); ++v) {
        auto* rgb_row = rgb.ptr<cv::Vec3f>(v);
        auto* depth_row = depth.ptr<float>(v);
        for (int u = tx * kTile; u < std::min(W, (tx + 1) * kTile); ++u) {
          const Vector3f d = R * Vector3f((float(u) - cx) / fx, (float(v) - cy) / fy, 1.0f);
          const Vector3f inv(1.0f / d.x(), 1.0f / d.y(), 1.0f / d.z());
          Hit hit;
          if (d.y() > 1e-6f) {  // the road surface y = 0
            float t = -C.y() * inv.y();
            float x = C.x() + t * d.x();
            if (t > kNear && t < hit.t && std::abs(x) < s.road_half) hit.t = t;
          }
          for (int i : bin) {
            const Prim& p = s.prims[size_t(i)];
            IntersectPrim(p, p.speed * t_sec, C, d, inv, i, &hit);
          }
          const float len = d.norm();
          Vector3f c;
          if (hit.t >= kFar) {
            Vector3f dn = d / len;
            float e = std::clamp(-dn.y() * 2.5f, 0.0f, 1.0f);
            c = l.sky_horizon * (1 - e) + l.sky_zenith * e;
            if (dn.dot(l.sun_dir) > 0.9995f && l.sun_color.maxCoeff() > 0.2f) c = Vector3f::Constant(3.0f);
            float f = std::exp(-l.fog_density * 60.0f);
            c = c * f + l.fog_color * (1 - f);
            depth_row[u] = 0;
          } else {
            const Vector3f x = C + hit.t * d;
            Surface surf;
            if (hit.prim < 0) {
              surf = ShadeRoad(s, x);
            } else {
              const Prim& p = s.prims[size_t(hit.prim)];
              surf = ShadePrim(s, p, p.speed * t_sec, x, hit.normal, t_sec);
            }
            c = Light(s, surf, x, hit.normal, C, fwd);
            float f = std::exp(-l.fog_density * hit.t * len);
            c = c * f + l.fog_color * (1 - f);
            depth_row[u] = hit.t;
          }
          rgb_row[u] = cv::Vec3f(c.x(), c.y(), c.z());
        }
      }
    }
  }
  // A touch of optical blur hides the aliasing of point-sampled textures.
  cv::GaussianBlur(rgb, rgb, cv::Size(3, 3), 0.6);
  // Exposure, sensor noise (hashed per pixel and frame: deterministic), gamma.
  cv::Mat out(H, W, CV_8UC3);
  const uint32_t noise_seed = uint32_t(s.seed * 2654435761ULL) ^ uint32_t(frame * 40503);
  for (int v = 0; v < H; ++v) {
    const auto* in = rgb.ptr<cv::Vec3f>(v);
    auto* o = out.ptr<cv::Vec3b>(v);
    for (int u = 0; u < W; ++u) {
      for (int k = 0; k < 3; ++k) {
        // Sum of two uniforms: a cheap bell-shaped noise with unit-ish spread.
        float n = HashF(u, v, k, noise_seed) + HashF(u, v, k + 3, noise_seed) - 1.0f;
        float x = std::max(0.0f, in[u][k] * l.exposure + n * 2.45f * l.noise_sigma);
        x = x / (1.0f + 0.15f * x);  // soft shoulder instead of hard clipping
        o[u][k] = cv::saturate_cast<uchar>(255.0f * std::pow(std::min(x, 1.0f), 1.0f / 2.2f));
      }
    }
  }
  *rgb_out = out;
  *depth_out = depth;
}

}  // namespace fleetcal::data::synth
