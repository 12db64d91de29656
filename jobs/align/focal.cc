#include "jobs/align/focal.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace fleetcal::align {

StatusOr<double> EstimateFocalWeiszfeld(const std::vector<float>& points,
                                        const std::vector<float>& weights, int height, int width,
                                        int iterations) {
  const size_t n = static_cast<size_t>(height) * width;
  if (height <= 0 || width <= 0 || points.size() != 3 * n || (!weights.empty() && weights.size() != n))
    return InvalidArgument("focal estimation: point map of " + std::to_string(points.size()) +
                           " floats and " + std::to_string(weights.size()) + " weights for " +
                           std::to_string(height) + "x" + std::to_string(width) + " pixels");
  // Per usable pixel: a = (x/z, y/z), p = (u', v'), weight.
  std::vector<double> ax, ay, px, py, w;
  ax.reserve(n);
  ay.reserve(n);
  px.reserve(n);
  py.reserve(n);
  w.reserve(n);
  for (int v = 0; v < height; ++v) {
    for (int u = 0; u < width; ++u) {
      const size_t k = static_cast<size_t>(v) * width + u;
      const double x = points[3 * k], y = points[3 * k + 1], z = points[3 * k + 2];
      const double wk = weights.empty() ? 1.0 : weights[k];
      if (!(z > 0.0) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z) ||
          !(wk > 0.0) || !std::isfinite(wk))
        continue;
      ax.push_back(x / z);
      ay.push_back(y / z);
      px.push_back(u - 0.5 * width);
      py.push_back(v - 0.5 * height);
      w.push_back(wk);
    }
  }
  if (w.size() < 2) return InvalidArgument("focal estimation: no pixel in front of the camera");
  auto weighted_ls = [&](const std::vector<double>& extra) {
    double num = 0.0, den = 0.0;
    for (size_t k = 0; k < w.size(); ++k) {
      const double wk = w[k] * (extra.empty() ? 1.0 : extra[k]);
      num += wk * (ax[k] * px[k] + ay[k] * py[k]);
      den += wk * (ax[k] * ax[k] + ay[k] * ay[k]);
    }
    return den > 0.0 ? num / den : 0.0;
  };
  double focal = weighted_ls({});
  std::vector<double> irls(w.size());
  for (int it = 0; it < iterations; ++it) {
    for (size_t k = 0; k < w.size(); ++k) {
      const double dx = px[k] - focal * ax[k], dy = py[k] - focal * ay[k];
      // Weiszfeld: re-weight by the inverse distance (floored: a pixel on the
      // current estimate would otherwise take all the weight).
      irls[k] = 1.0 / std::max(std::sqrt(dx * dx + dy * dy), 1e-8);
    }
    focal = weighted_ls(irls);
  }
  if (!(focal > 0.0) || !std::isfinite(focal))
    return InvalidArgument("focal estimation: estimate " + std::to_string(focal) +
                           " is not positive (point map not in its own camera frame?)");
  return focal;
}

}  // namespace fleetcal::align
