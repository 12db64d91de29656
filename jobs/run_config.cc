#include "jobs/run_config.h"

#include <algorithm>
#include <fstream>
#include <functional>
#include <map>
#include <set>

#include "common/fs.h"
#include "common/sha256.h"

namespace fleetcal::jobs {

namespace {

using nlohmann::json;

// Reads the fields of one JSON object into a struct, strictly: each key must be
// known and of the right type, so a typo like "iteratons" is an error, not a
// silently ignored setting.
class ObjectReader {
 public:
  ObjectReader(const json& j, std::string where) : j_(j), where_(std::move(where)) {}

  template <typename T>
  void Field(const std::string& key, T* out) {
    known_.insert(key);
    if (!status_.ok() || !j_.contains(key)) return;
    const json& v = j_.at(key);
    if constexpr (std::is_same_v<T, bool>) {
      if (!v.is_boolean()) return Fail(key, "a boolean");
      *out = v.get<bool>();
    } else if constexpr (std::is_integral_v<T>) {
      if (!v.is_number_integer()) return Fail(key, "an integer");
      *out = v.get<T>();
    } else if constexpr (std::is_floating_point_v<T>) {
      if (!v.is_number()) return Fail(key, "a number");
      *out = v.get<T>();
    } else {
      if (!v.is_string()) return Fail(key, "a string");
      *out = v.get<std::string>();
    }
  }

  void Object(const std::string& key, const std::function<Status(const json&, const std::string&)>& read) {
    known_.insert(key);
    if (!status_.ok() || !j_.contains(key)) return;
    if (!j_.at(key).is_object()) return Fail(key, "an object");
    status_ = read(j_.at(key), Path(key));
  }

  Status Finish() {
    if (!status_.ok()) return status_;
    for (auto it = j_.begin(); it != j_.end(); ++it) {
      if (!known_.count(it.key())) {
        std::string names;
        for (const auto& k : known_) names += (names.empty() ? "" : ", ") + k;
        return InvalidArgument("run config: unknown key '" + Path(it.key()) + "' (known here: " + names + ")");
      }
    }
    return Status::Ok();
  }

 private:
  std::string Path(const std::string& key) const { return where_.empty() ? key : where_ + "." + key; }
  void Fail(const std::string& key, const std::string& type) {
    status_ = InvalidArgument("run config: '" + Path(key) + "' must be " + type + ", got " + j_.at(key).dump());
  }

  const json& j_;
  std::string where_;
  std::set<std::string> known_;
  Status status_;
};

Status Require(bool ok, const std::string& what) {
  return ok ? Status::Ok() : InvalidArgument("run config: " + what);
}

// Configs of hash version 1 carry align.lr: then align.iterations, lr and
// reweight_every named the official Adam schedule and reached no solver, so
// every such job ran the solver's defaults. A config with the values version 1
// wrote by default (300, 0.01, 10) reads as those defaults, what it ran;
// other values of them are refused, as they would now mean something else.
StatusOr<json> WithoutAdamSchedule(const json& align) {
  if (!align.contains("lr")) return align;
  auto is = [&](const char* key, double old_default) {
    return !align.contains(key) || (align.at(key).is_number() && align.at(key).get<double>() == old_default);
  };
  if (!is("lr", 0.01) || !is("iterations", 300) || !is("reweight_every", 10))
    return InvalidArgument(
        "run config: 'align.lr' is no setting: the aligner is a Gauss-Newton block solver without a learning "
        "rate, and align.iterations and align.reweight_every count its outer iterations (defaults 200 and 1). "
        "Remove align.lr and give those two in solver iterations (a config with lr 0.01, iterations 300 and "
        "reweight_every 10, the old Adam-schedule defaults, still reads, as the solver defaults it ran)");
  json out = align;
  out.erase("lr");
  out.erase("iterations");
  out.erase("reweight_every");
  return out;
}

// "cuda" or "cuda:N", what torch::Device parses; "cudaX" or "cuda:-1" would
// pass a prefix test and fail on the worker.
bool IsCudaDevice(const std::string& device) {
  if (device == "cuda") return true;
  if (device.rfind("cuda:", 0) != 0) return false;
  const std::string index = device.substr(5);
  return !index.empty() && index.size() <= 3 &&
         std::all_of(index.begin(), index.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
}

}  // namespace

StatusOr<RunConfig> RunConfig::FromJson(const json& j) {
  if (!j.is_object()) return InvalidArgument("run config must be a JSON object, got " + j.dump());
  RunConfig c;
  ObjectReader r(j, "");
  r.Field("model", &c.model);
  r.Field("model_config", &c.model_config);
  r.Field("calib_split", &c.calib_split);
  r.Field("calib_images", &c.calib_images);
  r.Field("sample_seed", &c.sample_seed);
  r.Field("calib_sampling", &c.calib_sampling);
  r.Field("image_size", &c.image_size);
  r.Field("pair_graph", &c.pair_graph);
  r.Field("device", &c.device);
  r.Field("threads", &c.threads);
  r.Object("align", [&](const json& given, const std::string& w) {
    ASSIGN_OR_RETURN(const json o, WithoutAdamSchedule(given));
    ObjectReader a(o, w);
    a.Field("iterations", &c.align.iterations);
    a.Field("reweight_every", &c.align.reweight_every);
    a.Field("mu", &c.align.mu);
    a.Field("exclude_below", &c.align.exclude_below);
    a.Field("conf_transform", &c.align.conf_transform);
    a.Field("robust", &c.align.robust);
    a.Field("focal", &c.align.focal);
    return a.Finish();
  });
  r.Object("pseudo", [&](const json& o, const std::string& w) {
    ObjectReader a(o, w);
    a.Field("cutoff", &c.pseudo.cutoff);
    a.Field("select", &c.pseudo.select);
    a.Field("keep_fraction", &c.pseudo.keep_fraction);
    a.Field("source", &c.pseudo.source);
    a.Field("keep_by", &c.pseudo.keep_by);
    return a.Finish();
  });
  r.Object("lora", [&](const json& o, const std::string& w) {
    ObjectReader a(o, w);
    a.Field("rank", &c.lora.rank);
    a.Field("alpha", &c.lora.alpha);
    a.Field("targets", &c.lora.targets);
    a.Field("dtype", &c.lora.dtype);
    return a.Finish();
  });
  r.Object("train", [&](const json& o, const std::string& w) {
    ObjectReader a(o, w);
    a.Field("epochs", &c.train.epochs);
    a.Field("batch", &c.train.batch);
    a.Field("lr", &c.train.lr);
    a.Field("lr_min", &c.train.lr_min);
    a.Field("weight_decay", &c.train.weight_decay);
    a.Field("loss_alpha", &c.train.loss_alpha);
    a.Field("seed", &c.train.seed);
    return a.Finish();
  });
  r.Object("eval", [&](const json& o, const std::string& w) {
    ObjectReader a(o, w);
    a.Field("every", &c.eval.every);
    a.Field("max_frames", &c.eval.max_frames);
    return a.Finish();
  });
  RETURN_IF_ERROR(r.Finish());
  RETURN_IF_ERROR(c.Check());
  return c;
}

StatusOr<RunConfig> RunConfig::FromFile(const std::string& path) {
  ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  auto j = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return InvalidArgument("run config " + path + " is not valid JSON");
  auto c = FromJson(j);
  if (!c.ok()) return c.status().WithContext(path);
  return c;
}

Status RunConfig::Check() const {
  RETURN_IF_ERROR(Require(calib_split >= 2, "calib_split must be >= 2"));
  RETURN_IF_ERROR(Require(calib_images >= 2 && calib_images <= 64, "calib_images must be in [2, 64]"));
  RETURN_IF_ERROR(Require(calib_sampling == "random" || calib_sampling == "even",
                          "calib_sampling must be \"random\" or \"even\", got \"" + calib_sampling + "\""));
  RETURN_IF_ERROR(Require(image_size == 0 || (image_size >= 32 && image_size <= 2048 && image_size % 16 == 0),
                          "image_size must be 0 (the model's size) or a multiple of 16 in [32, 2048]"));
  bool graph_ok = pair_graph == "complete";
  for (const std::string prefix : {"swin-", "seq-"}) {
    if (pair_graph.rfind(prefix, 0) != 0) continue;
    try {
      size_t used = 0;
      const std::string k = pair_graph.substr(prefix.size());
      graph_ok = std::stoi(k, &used) >= 1 && used == k.size();
    } catch (...) {
      graph_ok = false;
    }
  }
  RETURN_IF_ERROR(Require(graph_ok, "pair_graph must be \"complete\", \"swin-K\" or \"seq-K\" (K >= 1), got \"" +
                                        pair_graph + "\""));
  RETURN_IF_ERROR(Require(device == "auto" || device == "cpu" || IsCudaDevice(device),
                          "device must be auto, cpu, cuda or cuda:N, got \"" + device + "\""));
  RETURN_IF_ERROR(Require(threads >= 0 && threads <= 256, "threads must be in [0, 256]"));
  RETURN_IF_ERROR(Require(align.iterations >= 1 && align.iterations <= 100000, "align.iterations must be in [1, 100000]"));
  RETURN_IF_ERROR(Require(align.reweight_every >= 1, "align.reweight_every must be >= 1"));
  RETURN_IF_ERROR(Require(align.mu > 0, "align.mu must be > 0"));
  RETURN_IF_ERROR(Require(align.exclude_below >= 0, "align.exclude_below must be >= 0"));
  RETURN_IF_ERROR(Require(align.conf_transform == "log" || align.conf_transform == "none",
                          "align.conf_transform must be \"log\" or \"none\""));
  RETURN_IF_ERROR(Require(align.focal == "fit" || align.focal == "known",
                          "align.focal must be \"fit\" or \"known\", got \"" + align.focal + "\""));
  RETURN_IF_ERROR(Require(pseudo.cutoff >= 0, "pseudo.cutoff must be >= 0"));
  RETURN_IF_ERROR(Require(pseudo.select == "calibrated" || pseudo.select == "raw",
                          "pseudo.select must be \"calibrated\" or \"raw\""));
  RETURN_IF_ERROR(Require(pseudo.keep_fraction >= 0 && pseudo.keep_fraction <= 1,
                          "pseudo.keep_fraction must be in [0, 1]"));
  RETURN_IF_ERROR(Require(pseudo.keep_by == "scene" || pseudo.keep_by == "view",
                          "pseudo.keep_by must be \"scene\" or \"view\", got \"" + pseudo.keep_by + "\""));
  RETURN_IF_ERROR(Require(pseudo.source == "alignment" || pseudo.source == "ground_truth" ||
                              pseudo.source == "ground_truth_all",
                          "pseudo.source must be \"alignment\", \"ground_truth\" or \"ground_truth_all\", got \"" +
                              pseudo.source + "\""));
  RETURN_IF_ERROR(Require(lora.rank >= 1 && lora.rank <= 1024, "lora.rank must be in [1, 1024]"));
  RETURN_IF_ERROR(Require(lora.alpha > 0, "lora.alpha must be > 0"));
  RETURN_IF_ERROR(Require(lora.targets == "attn", "lora.targets must be \"attn\" (every attention linear)"));
  RETURN_IF_ERROR(Require(lora.dtype == "f16" || lora.dtype == "f32", "lora.dtype must be \"f16\" or \"f32\""));
  // At least one epoch: the adapter is what training makes (the fine-tuning
  // loop refuses zero epochs, so a 0 would fail every calibrate job late).
  RETURN_IF_ERROR(Require(train.epochs >= 1 && train.epochs <= 1000, "train.epochs must be in [1, 1000]"));
  RETURN_IF_ERROR(Require(train.batch >= 1 && train.batch <= 256, "train.batch must be in [1, 256]"));
  RETURN_IF_ERROR(Require(train.lr > 0 && train.lr_min >= 0 && train.lr_min <= train.lr,
                          "train.lr must be > 0 and 0 <= train.lr_min <= train.lr"));
  RETURN_IF_ERROR(Require(train.weight_decay >= 0, "train.weight_decay must be >= 0"));
  RETURN_IF_ERROR(Require(train.loss_alpha >= 0, "train.loss_alpha must be >= 0 (0: the base model's own)"));
  RETURN_IF_ERROR(Require(eval.every >= 1, "eval.every must be >= 1"));
  // The evaluate job's ATE needs three test frames (two fix only the
  // similarity that the trajectory alignment removes).
  RETURN_IF_ERROR(Require(eval.max_frames == 0 || eval.max_frames >= 3, "eval.max_frames must be 0 (all) or >= 3"));
  return Status::Ok();
}

nlohmann::json RunConfig::ToJson() const {
  json j;  // nlohmann's json keeps keys sorted: the dump is canonical
  j["model"] = model;
  j["model_config"] = model_config;
  j["calib_split"] = calib_split;
  j["calib_images"] = calib_images;
  j["sample_seed"] = sample_seed;
  // Only when not the default, so that the hash (the lineage) of every
  // config written before the field existed stays what it was.
  if (calib_sampling != "random") j["calib_sampling"] = calib_sampling;
  j["image_size"] = image_size;
  j["pair_graph"] = pair_graph;
  j["device"] = device;
  j["threads"] = threads;
  j["align"] = {{"iterations", align.iterations},
                {"reweight_every", align.reweight_every}, {"mu", align.mu},
                {"exclude_below", align.exclude_below}, {"conf_transform", align.conf_transform},
                {"robust", align.robust}};
  if (align.focal != "fit") j["align"]["focal"] = align.focal;  // as calib_sampling
  j["pseudo"] = {{"cutoff", pseudo.cutoff}, {"select", pseudo.select}, {"keep_fraction", pseudo.keep_fraction}};
  if (pseudo.source != "alignment") j["pseudo"]["source"] = pseudo.source;  // as calib_sampling
  if (pseudo.keep_by != "scene") j["pseudo"]["keep_by"] = pseudo.keep_by;
  j["lora"] = {{"rank", lora.rank}, {"alpha", lora.alpha}, {"targets", lora.targets}, {"dtype", lora.dtype}};
  j["train"] = {{"epochs", train.epochs}, {"batch", train.batch}, {"lr", train.lr},
                {"lr_min", train.lr_min}, {"weight_decay", train.weight_decay},
                {"loss_alpha", train.loss_alpha}, {"seed", train.seed}};
  j["eval"] = {{"every", eval.every}, {"max_frames", eval.max_frames}};
  return j;
}

std::string RunConfig::Hash() const {
  return Sha256Hex("fleetcal run config v" + std::to_string(kHashVersion) + "\n" + ToJson().dump());
}

}  // namespace fleetcal::jobs
