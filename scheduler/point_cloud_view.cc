#include "scheduler/point_cloud_view.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <numeric>
#include <random>
#include <sstream>

#include "scheduler/html_text.h"

namespace fleetcal::scheduler::web {

using nlohmann::json;

namespace {

// Bytes of the PLY scalar types, by both of their names.
int ScalarBytes(const std::string& type) {
  static const std::map<std::string, int> kBytes = {
      {"char", 1},  {"uchar", 1},  {"int8", 1},   {"uint8", 1},   {"short", 2},  {"ushort", 2},
      {"int16", 2}, {"uint16", 2}, {"int", 4},    {"uint", 4},    {"int32", 4},  {"uint32", 4},
      {"float", 4}, {"float32", 4}, {"double", 8}, {"float64", 8}};
  auto it = kBytes.find(type);
  return it == kBytes.end() ? 0 : it->second;
}

double ReadScalar(const std::string& type, const char* p) {
  auto as = [p](auto v) {
    std::memcpy(&v, p, sizeof(v));  // little-endian hosts, as the format says
    return static_cast<double>(v);
  };
  if (type == "char" || type == "int8") return as(int8_t{});
  if (type == "uchar" || type == "uint8") return as(uint8_t{});
  if (type == "short" || type == "int16") return as(int16_t{});
  if (type == "ushort" || type == "uint16") return as(uint16_t{});
  if (type == "int" || type == "int32") return as(int32_t{});
  if (type == "uint" || type == "uint32") return as(uint32_t{});
  if (type == "float" || type == "float32") return as(float{});
  return as(double{});
}

struct Property {
  std::string type, name;
  int offset = 0;
};

// A number kept to 6 significant digits, so that the JSON holds "1.23457"
// rather than the 17 digits of a float widened to double.
double Short(double v) { return std::strtod(Fmt("%.6g", v).c_str(), nullptr); }

// `n` of the indices 0..total-1 (all when n >= total), in file order: a
// uniform sample with a fixed seed, the same on every request. Not even
// steps: the file lists each view's pixels row by row, and a fixed stride
// would keep the same image columns (or, in any periodic layout, one kind of
// point only).
std::vector<size_t> SampleIndices(size_t total, size_t n) {
  std::vector<size_t> idx(total);
  std::iota(idx.begin(), idx.end(), size_t{0});
  if (n >= total) return idx;
  std::mt19937_64 rng(0x5eed);
  for (size_t k = 0; k < n; ++k) {
    std::swap(idx[k], idx[k + std::uniform_int_distribution<size_t>(0, total - k - 1)(rng)]);
  }
  idx.resize(n);
  std::sort(idx.begin(), idx.end());
  return idx;
}

}  // namespace

StatusOr<std::vector<CloudPoint>> ParsePly(const std::string& bytes) {
  const size_t end = bytes.find("end_header\n");
  if (bytes.rfind("ply\n", 0) != 0 || end == std::string::npos) {
    return InvalidArgument("PLY: not a PLY file (no 'ply' line or no 'end_header')");
  }
  std::istringstream header(bytes.substr(0, end));
  std::string line;
  int64_t count = -1;
  int stride = 0;
  std::vector<Property> props;
  bool format_ok = false;
  while (std::getline(header, line)) {
    std::istringstream f(line);
    std::string word;
    f >> word;
    if (word == "format") {
      std::string format;
      f >> format;
      if (format != "binary_little_endian") {
        return InvalidArgument("PLY: format '" + format + "' is not read, only binary_little_endian");
      }
      format_ok = true;
    } else if (word == "element") {
      std::string name;
      f >> name;
      if (count >= 0) break;  // later elements (faces, ...) follow the vertices and are not read
      if (name != "vertex") return InvalidArgument("PLY: the first element is '" + name + "', not 'vertex'");
      if (!(f >> count) || count < 0) return InvalidArgument("PLY: 'element vertex' has no count");
    } else if (word == "property") {
      Property p;
      f >> p.type >> p.name;
      const int n = ScalarBytes(p.type);
      if (n == 0) return InvalidArgument("PLY: vertex property '" + p.name + "' of type '" + p.type + "' is not read");
      p.offset = stride;
      stride += n;
      props.push_back(p);
    }
  }
  if (!format_ok) return InvalidArgument("PLY: no 'format' line");
  if (count < 0) return InvalidArgument("PLY: no 'element vertex'");
  const Property* xyz[3] = {nullptr, nullptr, nullptr};
  const Property* rgb[3] = {nullptr, nullptr, nullptr};
  for (const auto& p : props) {
    const char* names[] = {"x", "y", "z", "red", "green", "blue"};
    for (int k = 0; k < 6; ++k) {
      if (p.name == names[k]) (k < 3 ? xyz[k] : rgb[k - 3]) = &p;
    }
  }
  if (!xyz[0] || !xyz[1] || !xyz[2]) return InvalidArgument("PLY: the vertices lack x, y or z");
  const size_t data = end + std::strlen("end_header\n");
  if (bytes.size() - data < static_cast<size_t>(count) * static_cast<size_t>(stride)) {
    return InvalidArgument("PLY: " + std::to_string(count) + " vertices of " + std::to_string(stride) +
                           " bytes announced, " + std::to_string(bytes.size() - data) + " bytes present");
  }
  std::vector<CloudPoint> points(static_cast<size_t>(count));
  for (int64_t i = 0; i < count; ++i) {
    const char* v = bytes.data() + data + static_cast<size_t>(i) * stride;
    CloudPoint& p = points[static_cast<size_t>(i)];
    p.x = static_cast<float>(ReadScalar(xyz[0]->type, v + xyz[0]->offset));
    p.y = static_cast<float>(ReadScalar(xyz[1]->type, v + xyz[1]->offset));
    p.z = static_cast<float>(ReadScalar(xyz[2]->type, v + xyz[2]->offset));
    uint8_t* c[3] = {&p.r, &p.g, &p.b};
    for (int k = 0; k < 3; ++k) {
      *c[k] = rgb[k] ? static_cast<uint8_t>(std::clamp(ReadScalar(rgb[k]->type, v + rgb[k]->offset), 0.0, 255.0))
                     : 160;
    }
  }
  return points;
}

json PointCloudViewOf(const std::string& job, const std::vector<CloudPoint>& points,
                      const std::vector<TumPose>& cameras, int max_points) {
  const size_t total = points.size();
  json positions = json::array(), colors = json::array();
  float lo[3] = {HUGE_VALF, HUGE_VALF, HUGE_VALF}, hi[3] = {-HUGE_VALF, -HUGE_VALF, -HUGE_VALF};
  for (size_t k : SampleIndices(total, static_cast<size_t>(std::max(max_points, 0)))) {
    const CloudPoint& p = points[k];
    const float xyz[3] = {p.x, p.y, p.z};
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) continue;
    for (int a = 0; a < 3; ++a) {
      positions.push_back(Short(xyz[a]));
      lo[a] = std::min(lo[a], xyz[a]), hi[a] = std::max(hi[a], xyz[a]);
    }
    colors.push_back(p.r), colors.push_back(p.g), colors.push_back(p.b);
  }
  json cams = json::array();
  for (const auto& c : cameras) {
    if (!c.centre.allFinite() || std::abs(c.world_from_cam.norm() - 1) > 1e-3) continue;
    const Eigen::Matrix3d r = c.world_from_cam.normalized().toRotationMatrix();
    json rot = json::array();
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) rot.push_back(Short(r(i, j)));
    cams.push_back({{"centre", {Short(c.centre.x()), Short(c.centre.y()), Short(c.centre.z())}},
                    {"rotation", rot}});
  }
  const size_t drawn = positions.size() / 3;
  json bounds = drawn == 0 ? json(nullptr)
                           : json{{"min", {lo[0], lo[1], lo[2]}}, {"max", {hi[0], hi[1], hi[2]}}};
  return {{"job", job},           {"points_total", total},  {"points_shown", drawn},
          {"max_points", max_points}, {"positions", positions}, {"colors", colors},
          {"bounds", bounds},     {"cameras", cams}};
}

}  // namespace fleetcal::scheduler::web
