#include "tools/pretrain_pairs.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <numeric>
#include <thread>

#include <spdlog/spdlog.h>

#include "common/segment_list.h"
#include "jobs/data/segment.h"
#include "jobs/handlers/pipeline.h"

namespace fleetcal::tools {

StatusOr<CompactSegment> LoadCompactSegment(const std::string& path, int image_size, int patch_size,
                                            FrameWindow window) {
  ASSIGN_OR_RETURN(data::Segment seg, data::ReadSegment(path));
  if (!seg.has_poses() || !seg.has_depth() || !seg.intrinsics) {
    return InvalidArgument(path + ": training pairs need ground-truth intrinsics, poses and depth");
  }
  const int total = static_cast<int>(seg.frames.size());
  if (window.first < 0 || window.count < 0) return InvalidArgument(path + ": a frame window cannot be negative");
  int n = total - window.first;
  if (window.count > 0) n = std::min(n, window.count);
  if (n < 2) {
    return InvalidArgument(path + ": needs at least 2 frames from frame " + std::to_string(window.first) + " (it has " +
                           std::to_string(total) + ")");
  }
  std::vector<int> positions(static_cast<size_t>(n));
  std::iota(positions.begin(), positions.end(), window.first);
  ASSIGN_OR_RETURN(jobs::ViewSet views, jobs::LoadViews(seg, positions, image_size, patch_size));
  if (views.gt_depth.size() != positions.size() || views.gt_focal.size() != positions.size())
    return InvalidArgument(path + ": a frame has no depth map");
  CompactSegment out;
  out.scene = seg.id;
  out.focal = views.gt_focal[0];
  for (size_t k = 0; k < positions.size(); ++k) {
    CompactFrame f;
    f.rgb = views.rgb[k];
    // Metres from 16-bit millimetres back to millimetres: exact.
    views.gt_depth[k].convertTo(f.depth_mm, CV_16U, 1000.0);
    f.world_from_cam = views.gt_world_from_cam[k];
    out.frames.push_back(std::move(f));
  }
  return out;
}

StatusOr<std::vector<CompactSegment>> LoadCompactList(const std::string& list, int image_size, int patch_size,
                                                      FrameWindow window, int threads) {
  ASSIGN_OR_RETURN(auto entries, ReadSegmentList(list));
  if (entries.empty()) return InvalidArgument(list + ": no segments");
  std::vector<StatusOr<CompactSegment>> loaded(entries.size(), Internal("not loaded"));
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t k; (k = next++) < entries.size();)
      loaded[k] = LoadCompactSegment(entries[k].path, image_size, patch_size, window);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::max(1, threads); ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  std::vector<CompactSegment> out;
  for (size_t k = 0; k < entries.size(); ++k) {
    if (!loaded[k].ok()) return loaded[k].status().WithContext(list + ":" + std::to_string(entries[k].line));
    out.push_back(std::move(*loaded[k]));
  }
  return out;
}

Status GapSampler::Check() const {
  if (min_gap < 1 || max_gap < min_gap)
    return InvalidArgument("gaps: need 1 <= min gap <= max gap, got " + std::to_string(min_gap) + " and " +
                           std::to_string(max_gap));
  if (!(power >= 0 && power <= 8)) return InvalidArgument("gaps: the gap power must be in [0, 8]");
  return Status::Ok();
}

int GapSampler::Sample(std::mt19937_64& rng, int longest) const {
  const int hi = std::max(1, std::min(max_gap, longest));
  const int lo = std::min(min_gap, hi);
  std::vector<double> weights;
  for (int d = lo; d <= hi; ++d) weights.push_back(std::pow(double(d), power));
  std::discrete_distribution<int> pick(weights.begin(), weights.end());
  return lo + pick(rng);
}

StatusOr<PairOrder> ParsePairOrder(const std::string& name) {
  if (name == "random") return PairOrder::kRandom;
  if (name == "time") return PairOrder::kTime;
  return InvalidArgument("pair order '" + name + "': random or time");
}

PairRef SamplePair(const std::vector<CompactSegment>& segments, const GapSampler& gaps, PairOrder order,
                   std::mt19937_64& rng) {
  PairRef p;
  p.segment = static_cast<size_t>(rng() % segments.size());
  const int n = static_cast<int>(segments[p.segment].frames.size());
  const int gap = gaps.Sample(rng, n - 1);
  p.first = static_cast<int>(rng() % uint64_t(n - gap));
  p.second = p.first + gap;
  if (order == PairOrder::kRandom && (rng() & 1)) std::swap(p.first, p.second);
  return p;
}

std::vector<PairRef> FixedPairsAtGap(const std::vector<CompactSegment>& segments, int gap, int count,
                                     PairOrder order, uint64_t seed) {
  std::vector<size_t> long_enough;
  for (size_t s = 0; s < segments.size(); ++s)
    if (static_cast<int>(segments[s].frames.size()) > gap) long_enough.push_back(s);
  std::vector<PairRef> out;
  if (long_enough.empty()) return out;
  std::mt19937_64 rng(seed ^ (uint64_t(gap) * 0x9E3779B97F4A7C15ULL));
  for (int k = 0; k < count; ++k) {
    PairRef p;
    p.segment = long_enough[static_cast<size_t>(k) % long_enough.size()];  // every segment in turn
    const int n = static_cast<int>(segments[p.segment].frames.size());
    p.first = static_cast<int>(rng() % uint64_t(n - gap));
    p.second = p.first + gap;
    if (order == PairOrder::kRandom && (k & 1)) std::swap(p.first, p.second);
    out.push_back(p);
  }
  return out;
}

namespace {

torch::Tensor ImageTensor(const cv::Mat& rgb) {
  // [H, W, 3] uint8 -> [3, H, W] in [-1, 1] (the official ImgNorm).
  return torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8)
      .permute({2, 0, 1})
      .to(torch::kFloat32)
      .div(127.5)
      .sub(1.0);
}

void PointsTensors(const cv::Mat& depth_mm, double focal, const Eigen::Matrix4d& cam_i_from_cam_j,
                   torch::Tensor* pts, torch::Tensor* valid) {
  cv::Mat depth;
  depth_mm.convertTo(depth, CV_32F, 1e-3);
  std::vector<float> p;
  std::vector<uint8_t> v;
  jobs::PointsInCam(depth, focal, cam_i_from_cam_j, &p, &v);
  const int64_t h = depth.rows, w = depth.cols;
  *pts = torch::from_blob(p.data(), {h, w, 3}, torch::kFloat32).clone();
  *valid = torch::from_blob(v.data(), {h, w}, torch::kUInt8).to(torch::kBool);
}

}  // namespace

PairBatch MakePairBatch(const std::vector<CompactSegment>& segments, const std::vector<PairRef>& pairs,
                        const torch::Device& device) {
  std::vector<torch::Tensor> i1, i2, g1, g2, v1, v2, still;
  for (const PairRef& p : pairs) {
    const CompactSegment& s = segments[p.segment];
    const CompactFrame& a = s.frames[static_cast<size_t>(p.first)];
    const CompactFrame& b = s.frames[static_cast<size_t>(p.second)];
    torch::Tensor pts, valid, pts_own, valid_own;
    PointsTensors(a.depth_mm, s.focal, Eigen::Matrix4d::Identity(), &pts, &valid);
    g1.push_back(pts);
    v1.push_back(valid);
    PointsTensors(b.depth_mm, s.focal, a.world_from_cam.inverse() * b.world_from_cam, &pts, &valid);
    g2.push_back(pts);
    v2.push_back(valid);
    PointsTensors(b.depth_mm, s.focal, Eigen::Matrix4d::Identity(), &pts_own, &valid_own);
    still.push_back(pts_own);
    i1.push_back(ImageTensor(a.rgb));
    i2.push_back(ImageTensor(b.rgb));
  }
  PairBatch out;
  out.img1 = torch::stack(i1).to(device);
  out.img2 = torch::stack(i2).to(device);
  out.target = {torch::stack(g1).to(device), torch::stack(g2).to(device), torch::stack(v1).to(device),
                torch::stack(v2).to(device)};
  out.pts2_no_motion = torch::stack(still).to(device);
  return out;
}

namespace {

// Each pair's predicted and true motion lengths (tools/pair_distance.h),
// appended to `predicted` and `truth`.
void AddMotionLengths(const std::vector<CompactSegment>& segments, const std::vector<PairRef>& pairs,
                      const model::Dust3rOutput& pred, const train::PairTargets& target, std::vector<double>* predicted,
                      std::vector<double>* truth) {
  const torch::Tensor pts1 = pred.pts3d1.to(torch::kCPU, torch::kFloat32).contiguous();
  const torch::Tensor pts2 = pred.pts3d2.to(torch::kCPU, torch::kFloat32).contiguous();
  const torch::Tensor conf2 = pred.conf2.to(torch::kCPU, torch::kFloat32).contiguous();
  const torch::Tensor gt_z1 = target.pts1.select(3, 2).to(torch::kCPU, torch::kFloat32).contiguous();
  const torch::Tensor valid1 = target.mask1.to(torch::kCPU, torch::kUInt8).contiguous();
  const torch::Tensor valid2 = target.mask2.to(torch::kCPU, torch::kUInt8).contiguous();
  const int H = static_cast<int>(pts1.size(1)), W = static_cast<int>(pts1.size(2));
  for (size_t k = 0; k < pairs.size(); ++k) {
    const int64_t b = static_cast<int64_t>(k);
    const CompactSegment& s = segments[pairs[k].segment];
    const Eigen::Matrix4d i_from_j = s.frames[static_cast<size_t>(pairs[k].first)].world_from_cam.inverse() *
                                     s.frames[static_cast<size_t>(pairs[k].second)].world_from_cam;
    const PairMaps maps{W,
                        H,
                        pts1[b].data_ptr<float>(),
                        pts2[b].data_ptr<float>(),
                        conf2[b].data_ptr<float>(),
                        gt_z1[b].data_ptr<float>(),
                        valid1[b].data_ptr<uint8_t>(),
                        valid2[b].data_ptr<uint8_t>()};
    predicted->push_back(PredictedMotionLength(maps, i_from_j.topLeftCorner<3, 3>(), s.focal));
    truth->push_back(i_from_j.topRightCorner<3, 1>().norm());
    spdlog::debug("pairs: {} frames {}-{}: predicted motion {:.2f} m, true {:.2f} m", s.scene, pairs[k].first,
                  pairs[k].second, predicted->back(), truth->back());
  }
}

}  // namespace

std::vector<GapErrors> MeasureAtGaps(model::Dust3rImpl& net, const std::vector<CompactSegment>& segments,
                                     const std::vector<int>& gaps, int pairs_per_gap, PairOrder order, int batch,
                                     const torch::Device& device) {
  torch::NoGradGuard no_grad;
  const bool was_training = net.is_training();
  net.eval();
  std::vector<GapErrors> out;
  for (int gap : gaps) {
    GapErrors g;
    g.gap = gap;
    std::vector<double> predicted, truth;
    const std::vector<PairRef> pairs = FixedPairsAtGap(segments, gap, pairs_per_gap, order, /*seed=*/12345);
    for (size_t first = 0; first < pairs.size(); first += static_cast<size_t>(batch)) {
      std::vector<PairRef> chunk(pairs.begin() + static_cast<std::ptrdiff_t>(first),
                                 pairs.begin() + static_cast<std::ptrdiff_t>(std::min(pairs.size(), first + batch)));
      PairBatch b = MakePairBatch(segments, chunk, device);
      auto pred = net.forward(b.img1, b.img2);
      auto err = train::PairRegressionErrors(pred.pts3d1, pred.pts3d2, b.target).sum(0).cpu();
      auto blind = train::PairRegressionErrors(b.target.pts1, b.pts2_no_motion, b.target).sum(0).cpu();
      g.view1 += err[0].item<double>();
      g.view2 += err[1].item<double>();
      g.view2_no_motion += blind[1].item<double>();
      g.pairs += static_cast<int>(chunk.size());
      AddMotionLengths(segments, chunk, pred, b.target, &predicted, &truth);
    }
    g.motion = MeasureMotionLengthSkill(predicted, truth);
    if (g.pairs > 0) {
      g.view1 /= g.pairs;
      g.view2 /= g.pairs;
      g.view2_no_motion /= g.pairs;
    }
    out.push_back(g);
  }
  if (was_training) net.train();
  return out;
}

CompletionFigures MeasureCompletion(model::Dust3rImpl& net, train::CompletionHeadImpl& head,
                                    const std::vector<CompactSegment>& segments, const std::vector<int>& gaps,
                                    int pairs_per_gap, PairOrder order, int batch, double mask_ratio,
                                    const torch::Device& device) {
  torch::NoGradGuard no_grad;
  const bool was_training = net.is_training();
  net.eval();
  head.eval();
  std::mt19937_64 masks(777);
  CompletionFigures f;
  for (int gap : gaps) {
    const std::vector<PairRef> pairs = FixedPairsAtGap(segments, gap, pairs_per_gap, order, /*seed=*/12345);
    for (size_t first = 0; first + 1 < pairs.size(); first += static_cast<size_t>(batch)) {
      std::vector<PairRef> chunk(pairs.begin() + static_cast<std::ptrdiff_t>(first),
                                 pairs.begin() + static_cast<std::ptrdiff_t>(std::min(pairs.size(), first + batch)));
      if (chunk.size() < 2) continue;  // a stranger needs another pair in the batch
      PairBatch b = MakePairBatch(segments, chunk, device);
      const int64_t n = b.img1.size(0);
      const int64_t patches = (b.img1.size(2) / net.config().patch_size) * (b.img1.size(3) / net.config().patch_size);
      auto visible = train::SampleVisiblePatches(n, patches, mask_ratio, masks);
      auto stranger = b.img2.roll(1, 0);
      f.with_partner += train::CompletionLoss(net, head, b.img1, b.img2, visible).item<double>() * double(n);
      f.with_stranger += train::CompletionLoss(net, head, b.img1, stranger, visible).item<double>() * double(n);
      f.pairs += static_cast<int>(n);
    }
  }
  if (f.pairs > 0) {
    f.with_partner /= f.pairs;
    f.with_stranger /= f.pairs;
  }
  if (was_training) {
    net.train();
    head.train();
  }
  return f;
}

namespace {

// [B, H, W, 3] points over their mean distance to the origin on `mask`'s pixels.
torch::Tensor NormalizedByMeanDistance(const torch::Tensor& pts, const torch::Tensor& mask) {
  const torch::Tensor m = mask.to(pts.dtype());
  const torch::Tensor z = (pts.norm(2, -1) * m).sum({1, 2}) / m.sum({1, 2}).clamp_min(1);
  return pts / z.clamp_min(1e-8).view({-1, 1, 1, 1});
}

// Mean over `mask`'s pixels of |a - b|, summed over the batch's pairs.
double MaskedDistanceSum(const torch::Tensor& a, const torch::Tensor& b, const torch::Tensor& mask) {
  const torch::Tensor m = mask.to(a.dtype());
  return (((a - b).norm(2, -1) * m).sum({1, 2}) / m.sum({1, 2}).clamp_min(1)).sum().item<double>();
}

}  // namespace

PartnerSpread MeasurePartnerSpread(model::Dust3rImpl& net, const std::vector<CompactSegment>& segments,
                                   int near_gap, int far_gap, int count, int batch, const torch::Device& device) {
  torch::NoGradGuard no_grad;
  const bool was_training = net.is_training();
  net.eval();
  // The far pairs decide which view-1 frames qualify; the near ones share them.
  std::vector<PairRef> far = FixedPairsAtGap(segments, far_gap, count, PairOrder::kTime, /*seed=*/54321);
  PartnerSpread out;
  for (size_t first = 0; first < far.size(); first += static_cast<size_t>(batch)) {
    std::vector<PairRef> far_chunk(far.begin() + static_cast<std::ptrdiff_t>(first),
                                   far.begin() + static_cast<std::ptrdiff_t>(std::min(far.size(), first + batch)));
    std::vector<PairRef> near_chunk = far_chunk;
    for (PairRef& p : near_chunk) p.second = p.first + near_gap;
    PairBatch nb = MakePairBatch(segments, near_chunk, device), fb = MakePairBatch(segments, far_chunk, device);
    const torch::Tensor mask = nb.target.mask1;  // view 1's truth: the same frame in both
    const torch::Tensor a = NormalizedByMeanDistance(net.forward(nb.img1, nb.img2).pts3d1, mask);
    const torch::Tensor b = NormalizedByMeanDistance(net.forward(fb.img1, fb.img2).pts3d1, mask);
    const torch::Tensor truth = NormalizedByMeanDistance(nb.target.pts1, mask);
    out.spread += MaskedDistanceSum(a, b, mask);
    out.error += 0.5 * (MaskedDistanceSum(a, truth, mask) + MaskedDistanceSum(b, truth, mask));
    out.pairs += static_cast<int>(far_chunk.size());
  }
  if (out.pairs > 0) {
    out.spread /= out.pairs;
    out.error /= out.pairs;
  }
  if (was_training) net.train();
  return out;
}

}  // namespace fleetcal::tools
