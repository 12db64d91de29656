#include "jobs/model/inference.h"

#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace fleetcal::model {

Status PreprocessOptions::Check() const {
  if (patch_size <= 0) return InvalidArgument("preprocess: patch_size must be > 0");
  if (resize && size < patch_size) {
    return InvalidArgument("preprocess: size must be at least the patch size");
  }
  return Status::Ok();
}

Status InferenceOptions::Check() const {
  if (batch_size <= 0) return InvalidArgument("inference: batch_size must be > 0");
  if (threads < 0) return InvalidArgument("inference: threads must be >= 0");
  return ParseDevice(device).status();
}

torch::Tensor NormalizeRgb(const torch::Tensor& rgb_u8) {
  // ToTensor (x / 255, HWC -> CHW) then Normalize(0.5, 0.5).
  auto x = rgb_u8.permute({2, 0, 1}).to(torch::kFloat).div(255.0f);
  return x.sub(0.5f).div(0.5f).contiguous();
}

StatusOr<torch::Tensor> PreprocessImage(const cv::Mat& image, const PreprocessOptions& o) {
  RETURN_IF_ERROR(o.Check());
  if (image.empty()) return InvalidArgument("preprocess: empty image");
  if (image.depth() != CV_8U) return InvalidArgument("preprocess: expected an 8-bit image");
  cv::Mat rgb;
  try {
    switch (image.channels()) {
      case 1: cv::cvtColor(image, rgb, cv::COLOR_GRAY2RGB); break;
      case 3: cv::cvtColor(image, rgb, cv::COLOR_BGR2RGB); break;
      case 4: cv::cvtColor(image, rgb, cv::COLOR_BGRA2RGB); break;
      default: return InvalidArgument("preprocess: unsupported channel count");
    }
    const int w1 = rgb.cols, h1 = rgb.rows;
    if (o.resize) {
      // _resize_pil_image: long side to `long_edge`, each side round(x * long_edge / S).
      double long_edge = o.size;
      if (o.size == 224) long_edge = std::nearbyint(224.0 * std::max(double(w1) / h1, double(h1) / w1));
      const int s = std::max(w1, h1);
      const int w = static_cast<int>(std::nearbyint(w1 * long_edge / s));
      const int h = static_cast<int>(std::nearbyint(h1 * long_edge / s));
      if (w != w1 || h != h1) {
        cv::Mat resized;
        cv::resize(rgb, resized, cv::Size(w, h), 0, 0, s > long_edge ? cv::INTER_AREA : cv::INTER_CUBIC);
        rgb = resized;
      }
    }
    const int w = rgb.cols, h = rgb.rows;
    const int cx = w / 2, cy = h / 2;
    int halfw, halfh;
    if (o.resize && o.size == 224) {
      halfw = halfh = std::min(cx, cy);
    } else {
      // Twice the half-width, floored to the patch grid; a square image becomes 4:3.
      halfw = ((2 * cx) / o.patch_size) * o.patch_size / 2;
      halfh = ((2 * cy) / o.patch_size) * o.patch_size / 2;
      if (!o.square_ok && w == h) halfh = 3 * halfw / 4;
    }
    if (halfw <= 0 || halfh <= 0) {
      return InvalidArgument("preprocess: image of " + std::to_string(w1) + "x" +
                             std::to_string(h1) + " is smaller than one patch");
    }
    cv::Mat crop = rgb(cv::Rect(cx - halfw, cy - halfh, 2 * halfw, 2 * halfh)).clone();
    auto t = torch::from_blob(crop.data, {crop.rows, crop.cols, 3}, torch::kUInt8);
    return NormalizeRgb(t);  // a new tensor: nothing points into `crop`
  } catch (const cv::Exception& e) {
    return InvalidArgument(std::string("preprocess: ") + e.what());
  }
}

StatusOr<torch::Tensor> LoadImageForModel(const std::string& path, const PreprocessOptions& o) {
  cv::Mat img;
  try {
    img = cv::imread(path, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return InvalidArgument("image " + path + ": " + e.what());
  }
  if (img.empty()) return InvalidArgument("image " + path + ": missing or not a readable image");
  auto t = PreprocessImage(img, o);
  if (!t.ok()) return t.status().WithContext("image " + path);
  return t;
}

std::vector<std::pair<int, int>> SymmetricPairs(int n) {
  std::vector<std::pair<int, int>> out;
  for (int i = 0; i < n; ++i) {
    for (int j = i + 1; j < n; ++j) {
      out.emplace_back(i, j);
      out.emplace_back(j, i);
    }
  }
  return out;
}

StatusOr<std::vector<PairPrediction>> InferPairs(Dust3rImpl& model,
                                                 const std::vector<torch::Tensor>& images,
                                                 const std::vector<std::pair<int, int>>& pairs,
                                                 const InferenceOptions& o) {
  RETURN_IF_ERROR(o.Check());
  ASSIGN_OR_RETURN(torch::Device device, ParseDevice(o.device));
  for (const auto& [i, j] : pairs) {
    if (i < 0 || j < 0 || i >= static_cast<int>(images.size()) ||
        j >= static_cast<int>(images.size())) {
      return InvalidArgument("inference: pair (" + std::to_string(i) + ", " + std::to_string(j) +
                             ") is out of range");
    }
  }
  for (size_t k = 0; k < images.size(); ++k) {
    const auto& im = images[k];
    const int p = model.config().patch_size;
    if (im.dim() != 3 || im.size(0) != 3 || im.size(1) % p || im.size(2) % p) {
      return InvalidArgument("inference: image " + std::to_string(k) +
                             " must be [3, H, W] with H, W multiples of " + std::to_string(p));
    }
  }
  if (o.threads > 0) torch::set_num_threads(o.threads);
  std::vector<PairPrediction> out;
  out.reserve(pairs.size());
  try {
    torch::NoGradGuard no_grad;
    model.eval();
    size_t k = 0;
    while (k < pairs.size()) {
      // A batch: up to batch_size consecutive pairs whose shapes agree.
      const auto s1 = images[pairs[k].first].sizes();
      const auto s2 = images[pairs[k].second].sizes();
      size_t end = k + 1;
      while (end < pairs.size() && end - k < static_cast<size_t>(o.batch_size) &&
             images[pairs[end].first].sizes() == s1 && images[pairs[end].second].sizes() == s2) {
        ++end;
      }
      std::vector<torch::Tensor> v1, v2;
      for (size_t e = k; e < end; ++e) {
        v1.push_back(images[pairs[e].first]);
        v2.push_back(images[pairs[e].second]);
      }
      auto img1 = torch::stack(v1).to(device, torch::kFloat);
      auto img2 = torch::stack(v2).to(device, torch::kFloat);
      // Both directions of each pair next to each other: encode each image once.
      bool symmetric = (end - k) % 2 == 0;
      for (size_t e = k; symmetric && e < end; e += 2) {
        symmetric = pairs[e + 1].first == pairs[e].second && pairs[e + 1].second == pairs[e].first;
      }
      Dust3rOutput r = symmetric ? model.ForwardSymmetrized(img1, img2) : model.forward(img1, img2);
      auto p1 = r.pts3d1.to(torch::kCPU), c1 = r.conf1.to(torch::kCPU);
      auto p2 = r.pts3d2.to(torch::kCPU), c2 = r.conf2.to(torch::kCPU);
      for (size_t e = k; e < end; ++e) {
        const int64_t b = static_cast<int64_t>(e - k);
        PairPrediction pp;
        pp.i = pairs[e].first;
        pp.j = pairs[e].second;
        pp.pts3d_i = p1[b];
        pp.conf_i = c1.defined() ? c1[b] : torch::Tensor();
        pp.pts3d_j = p2[b];
        pp.conf_j = c2.defined() ? c2[b] : torch::Tensor();
        out.push_back(std::move(pp));
      }
      k = end;
    }
  } catch (const c10::Error& e) {
    std::string what = e.what_without_backtrace();
    // Out of memory (on a GPU, usually) may succeed elsewhere; anything else is a bug.
    if (what.find("out of memory") != std::string::npos) {
      return ResourceExhausted("inference: " + what);
    }
    return Internal("inference: " + what);
  }
  return out;
}

}  // namespace fleetcal::model
