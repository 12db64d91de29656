// fleetcal infer: DUSt3R on one image pair; writes the four official outputs
// (pred1_pts3d, pred1_conf, pred2_pts3d_in_other_view, pred2_conf) so that
// anyone can hold them against the official model's, and optionally a PLY.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "common/sha256.h"
#include "jobs/model/dust3r.h"
#include "jobs/model/inference.h"
#include "jobs/model/lora.h"
#include "jobs/model/tensor_io.h"
#include "tools/command.h"

namespace fleetcal::tools {
namespace {

struct InferCliOptions {
  std::string model;
  std::string config;
  std::string adapter;
  std::vector<std::string> images;
  std::string out;
  std::string ply;
  int size = 512;
  bool no_resize = false;
  std::string device = "cpu";
  int threads = 1;
  double min_conf = 0.0;
};

// Binary little-endian PLY of both views' points (view 1's frame), coloured by
// their pixels, keeping points with confidence >= min_conf.
Status WritePly(const std::string& path, const std::vector<torch::Tensor>& pts,
                const std::vector<torch::Tensor>& conf, const std::vector<torch::Tensor>& imgs,
                double min_conf) {
  std::string body;
  int64_t count = 0;
  for (size_t v = 0; v < pts.size(); ++v) {
    auto p = pts[v].reshape({-1, 3}).contiguous();                         // [N, 3]
    auto c = conf[v].reshape({-1}).contiguous();                           // [N]
    auto rgb = ((imgs[v].permute({1, 2, 0}).reshape({-1, 3}) + 1.0) * 127.5)
                   .round()
                   .clamp(0, 255)
                   .to(torch::kUInt8)
                   .contiguous();  // [N, 3]
    const float* pp = p.data_ptr<float>();
    const float* cp = c.data_ptr<float>();
    const uint8_t* rp = rgb.data_ptr<uint8_t>();
    for (int64_t i = 0; i < p.size(0); ++i) {
      if (cp[i] < min_conf) continue;
      body.append(reinterpret_cast<const char*>(pp + 3 * i), 12);
      body.append(reinterpret_cast<const char*>(rp + 3 * i), 3);
      ++count;
    }
  }
  std::ofstream f(path, std::ios::binary);
  if (!f) return IoError("cannot write " + path);
  f << "ply\nformat binary_little_endian 1.0\ncomment fleetcal infer, view 1's frame\n"
    << "element vertex " << count << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  f.write(body.data(), static_cast<std::streamsize>(body.size()));
  if (!f) return IoError("writing " + path + " failed");
  return Status::Ok();
}

int ExitFor(const Status& st) {
  return st.code() == StatusCode::kInvalidArgument || st.code() == StatusCode::kNotFound ||
                 st.code() == StatusCode::kDataLoss ||
                 st.code() == StatusCode::kFailedPrecondition
             ? kExitUsage
             : kExitFailed;
}

int RunInfer(const InferCliOptions& o) {
  if (o.threads <= 0) {
    std::cerr << "infer: --threads must be > 0\n";
    return kExitUsage;
  }
  torch::set_num_threads(o.threads);
  auto model = model::LoadModel(o.model, o.config, o.device);
  if (!model.ok()) {
    std::cerr << "infer: " << model.status().message() << "\n";
    return ExitFor(model.status());
  }
  if (!o.adapter.empty()) {
    auto sha = Sha256File(o.model);
    if (!sha.ok()) {
      std::cerr << "infer: " << sha.status().message() << "\n";
      return kExitFailed;
    }
    auto loaded = model::LoadAdapter(**model, o.adapter, *sha);
    if (!loaded.ok()) {
      std::cerr << "infer: " << loaded.status().message() << "\n";
      return ExitFor(loaded.status());
    }
    model::MergeLora(**model);  // one matmul per layer instead of three
  }
  model::PreprocessOptions pre;
  pre.size = o.size;
  pre.resize = !o.no_resize;
  pre.patch_size = (*model)->config().patch_size;
  std::vector<torch::Tensor> imgs;
  for (const auto& path : o.images) {
    auto t = model::LoadImageForModel(path, pre);
    if (!t.ok()) {
      std::cerr << "infer: " << t.status().message() << "\n";
      return kExitUsage;
    }
    imgs.push_back(*t);
  }
  model::InferenceOptions inf;
  inf.device = o.device;
  inf.batch_size = 1;
  auto preds = model::InferPairs(**model, imgs, {{0, 1}}, inf);
  if (!preds.ok()) {
    std::cerr << "infer: " << preds.status().message() << "\n";
    return kExitFailed;
  }
  const auto& p = preds->front();
  std::map<std::string, std::string> meta = {
      {"model", o.model},
      {"image1", o.images[0]},
      {"image2", o.images[1]},
      {"H1", std::to_string(imgs[0].size(1))},
      {"W1", std::to_string(imgs[0].size(2))},
      {"H2", std::to_string(imgs[1].size(1))},
      {"W2", std::to_string(imgs[1].size(2))},
      {"layout", "pts3d [1,H,W,3] in view 1's frame; conf [1,H,W]"}};
  if (!o.adapter.empty()) meta["adapter"] = o.adapter;
  Status st = model::WriteTensors(o.out,
                                  {{"pred1_pts3d", p.pts3d_i.unsqueeze(0)},
                                   {"pred1_conf", p.conf_i.unsqueeze(0)},
                                   {"pred2_pts3d_in_other_view", p.pts3d_j.unsqueeze(0)},
                                   {"pred2_conf", p.conf_j.unsqueeze(0)}},
                                  meta);
  if (!st.ok()) {
    std::cerr << "infer: " << st.message() << "\n";
    return kExitFailed;
  }
  if (!o.ply.empty()) {
    st = WritePly(o.ply, {p.pts3d_i, p.pts3d_j}, {p.conf_i, p.conf_j}, imgs, o.min_conf);
    if (!st.ok()) {
      std::cerr << "infer: " << st.message() << "\n";
      return kExitFailed;
    }
  }
  std::cout << "infer: " << o.images[0] << " (" << imgs[0].size(2) << "x" << imgs[0].size(1)
            << ") + " << o.images[1] << " (" << imgs[1].size(2) << "x" << imgs[1].size(1)
            << ") -> " << o.out << (o.ply.empty() ? "" : " + " + o.ply) << "\n";
  return kExitOk;
}

Command kInfer("infer", "Run DUSt3R on one image pair and write its point maps",
               [](CLI::App* app) -> RunFn {
                 auto o = std::make_shared<InferCliOptions>();
                 app->add_option("--model", o->model, "base weights (.safetensors)")
                     ->required();
                 app->add_option("--config", o->config,
                                 "model config JSON (default: the weights' metadata or "
                                 "WEIGHTS.json)");
                 app->add_option("--adapter", o->adapter, "a LoRA adapter to apply");
                 app->add_option("images", o->images, "IMG1 IMG2")->required()->expected(2);
                 app->add_option("--out", o->out, "predictions (.safetensors)")->required();
                 app->add_option("--ply", o->ply, "also write the points as a PLY");
                 app->add_option("--min-conf", o->min_conf, "PLY: keep points with conf >= this")
                     ->capture_default_str();
                 auto* size = app->add_option("--size", o->size, "long side after resizing")
                                  ->capture_default_str();
                 app->add_flag("--no-resize", o->no_resize,
                               "keep the resolution (only crop to the patch grid)")
                     ->excludes(size);
                 app->add_option("--device", o->device, "cpu, cuda, cuda:N")
                     ->capture_default_str();
                 app->add_option("--threads", o->threads, "torch CPU threads")
                     ->capture_default_str();
                 return [o] { return RunInfer(*o); };
               });

}  // namespace
}  // namespace fleetcal::tools
