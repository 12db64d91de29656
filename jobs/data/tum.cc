#include "jobs/data/tum.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <Eigen/Geometry>

namespace fleetcal::data {
namespace fs = std::filesystem;
namespace {

struct Row {
  double t = 0;
  std::vector<std::string> fields;  // after the timestamp
};

// "timestamp field..." lines; `fields` is how many must follow the timestamp.
StatusOr<std::vector<Row>> ReadList(const std::string& path, size_t fields) {
  std::ifstream in(path);
  if (!in) return NotFound(path + ": cannot open");
  std::vector<Row> rows;
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (auto h = line.find('#'); h != std::string::npos) line.resize(h);
    std::istringstream ls(line);
    std::vector<std::string> tok;
    for (std::string t; ls >> t;) tok.push_back(t);
    if (tok.empty()) continue;
    const std::string where = path + ":" + std::to_string(line_no);
    if (tok.size() != fields + 1) {
      return InvalidArgument(where + ": expected " + std::to_string(fields + 1) + " fields, got " +
                             std::to_string(tok.size()));
    }
    Row r;
    char* end = nullptr;
    r.t = std::strtod(tok[0].c_str(), &end);
    if (end == tok[0].c_str() || *end != '\0') return InvalidArgument(where + ": bad timestamp '" + tok[0] + "'");
    r.fields.assign(tok.begin() + 1, tok.end());
    rows.push_back(std::move(r));
  }
  return rows;
}

}  // namespace

Intrinsics TumIntrinsicsForFolder(const std::string& dir) {
  std::string name = fs::path(dir).lexically_normal().filename().string();
  if (name.empty()) name = fs::path(dir).lexically_normal().parent_path().filename().string();
  std::transform(name.begin(), name.end(), name.begin(), ::tolower);
  auto has = [&](const char* a, const char* b) {
    return name.find(a) != std::string::npos || name.find(b) != std::string::npos;
  };
  if (has("freiburg1", "fr1")) return {517.3, 516.5, 318.6, 255.3};
  if (has("freiburg2", "fr2")) return {520.9, 521.0, 325.1, 249.7};
  if (has("freiburg3", "fr3")) return {535.4, 539.2, 320.1, 247.6};
  return {525.0, 525.0, 319.5, 239.5};
}

std::vector<std::pair<size_t, size_t>> AssociateTimestamps(const std::vector<double>& a,
                                                           const std::vector<double>& b,
                                                           double max_difference) {
  // associate.py builds every candidate pair under the threshold and takes them
  // greedily by difference; with sorted lists only a window of b can match each a.
  struct Cand { double diff; size_t i, j; };
  std::vector<size_t> order_b(b.size());
  for (size_t j = 0; j < b.size(); ++j) order_b[j] = j;
  std::sort(order_b.begin(), order_b.end(), [&](size_t x, size_t y) { return b[x] < b[y]; });
  std::vector<double> sorted_b;
  for (size_t j : order_b) sorted_b.push_back(b[j]);
  std::vector<Cand> cands;
  for (size_t i = 0; i < a.size(); ++i) {
    auto lo = std::lower_bound(sorted_b.begin(), sorted_b.end(), a[i] - max_difference);
    for (auto it = lo; it != sorted_b.end() && *it < a[i] + max_difference; ++it) {
      double d = std::abs(a[i] - *it);
      if (d < max_difference) cands.push_back({d, i, order_b[size_t(it - sorted_b.begin())]});
    }
  }
  std::stable_sort(cands.begin(), cands.end(), [](const Cand& x, const Cand& y) { return x.diff < y.diff; });
  std::vector<bool> used_a(a.size()), used_b(b.size());
  std::vector<std::pair<size_t, size_t>> out;
  for (const auto& c : cands) {
    if (used_a[c.i] || used_b[c.j]) continue;
    used_a[c.i] = used_b[c.j] = true;
    out.emplace_back(c.i, c.j);
  }
  std::sort(out.begin(), out.end(), [&](const auto& x, const auto& y) { return a[x.first] < a[y.first]; });
  return out;
}

StatusOr<Segment> ReadTumSegment(const std::string& dir, const ReadOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFound(dir + ": TUM sequence folder does not exist");
  const fs::path root(dir);
  ASSIGN_OR_RETURN(auto rgb, ReadList((root / "rgb.txt").string(), 1));
  ASSIGN_OR_RETURN(auto depth, ReadList((root / "depth.txt").string(), 1));
  std::vector<Row> gt;
  const bool has_gt = fs::exists(root / "groundtruth.txt", ec);
  if (has_gt) {
    ASSIGN_OR_RETURN(gt, ReadList((root / "groundtruth.txt").string(), 7));
  }
  auto times = [](const std::vector<Row>& rows) {
    std::vector<double> t;
    for (const auto& r : rows) t.push_back(r.t);
    return t;
  };
  const std::vector<double> t_rgb = times(rgb);
  auto rgb_depth = AssociateTimestamps(t_rgb, times(depth));
  std::vector<long> gt_of_rgb(rgb.size(), -1);
  if (has_gt) {
    for (auto [i, j] : AssociateTimestamps(t_rgb, times(gt))) gt_of_rgb[i] = long(j);
  }

  Segment seg;
  seg.path = dir;
  seg.format = "tum";
  seg.camera = "kinect";
  std::string id = root.lexically_normal().filename().string();
  if (id.empty()) id = root.lexically_normal().parent_path().filename().string();
  seg.id = id;
  seg.depth_scale = 1.0 / 5000.0;
  seg.intrinsics = TumIntrinsicsForFolder(dir);
  for (auto [i, j] : rgb_depth) {
    if (has_gt && gt_of_rgb[i] < 0) continue;
    SegmentFrame f;
    f.index = int64_t(seg.frames.size());
    f.timestamp = rgb[i].t;
    f.image_path = (root / rgb[i].fields[0]).string();
    f.depth_path = (root / depth[j].fields[0]).string();
    seg.frames.push_back(f);
    if (has_gt) {
      const auto& g = gt[size_t(gt_of_rgb[i])].fields;
      double v[7];
      for (int k = 0; k < 7; ++k) v[k] = std::strtod(g[size_t(k)].c_str(), nullptr);
      // groundtruth.txt: tx ty tz qx qy qz qw, the optical centre in the world.
      Eigen::Quaterniond q(v[6], v[3], v[4], v[5]);
      if (std::abs(q.norm() - 1.0) > 1e-2) {
        return InvalidArgument((root / "groundtruth.txt").string() + ": quaternion at t=" +
                               std::to_string(gt[size_t(gt_of_rgb[i])].t) + " is not unit length");
      }
      Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
      m.topLeftCorner<3, 3>() = q.normalized().toRotationMatrix();
      m.topRightCorner<3, 1>() = Eigen::Vector3d(v[0], v[1], v[2]);
      seg.world_from_cam.push_back(m);
    }
  }
  if (seg.frames.empty()) {
    return InvalidArgument(dir + ": no rgb frame has a depth" + std::string(has_gt ? " and a pose" : "") +
                           " within 0.02 s");
  }
  ASSIGN_OR_RETURN(ImageHeader first, ReadImageHeader(seg.frames[0].image_path));
  seg.width = first.width;
  seg.height = first.height;
  seg.fps = 30;
  if (options.check_files || options.decode) {
    for (size_t i = 0; i < seg.frames.size(); ++i) {
      for (const std::string* p : {&seg.frames[i].image_path, &seg.frames[i].depth_path}) {
        ASSIGN_OR_RETURN(ImageHeader h, ReadImageHeader(*p));
        if (h.width != seg.width || h.height != seg.height) {
          return InvalidArgument(*p + ": frame size differs from the sequence's first frame");
        }
      }
      if (options.decode) {
        auto img = LoadFrameRgb(seg, i);
        if (!img.ok()) return img.status();
      }
    }
  }
  return seg;
}

}  // namespace fleetcal::data
