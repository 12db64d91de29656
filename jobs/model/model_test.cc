// Golden tests against the official DUSt3R (testdata/dust3r), the
// released configuration's key list, and checkpoint errors.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <gtest/gtest.h>

#include "common/fs.h"
#include "jobs/model/dust3r.h"
#include "jobs/model/hashgen.h"
#include "jobs/model/tensor_io.h"
#include "tests/testdata.h"

namespace fleetcal::model {
namespace {

const std::string kRef = testdata::Dust3rReferenceDir();

std::string TempDir() {
  auto dir = std::filesystem::temp_directory_path() /
             ("fleetcal_model_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string();
}

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  return (a.to(torch::kDouble) - b.to(torch::kDouble)).abs().max().item<double>();
}

struct Golden {
  torch::Tensor img1, img2;
  std::unique_ptr<SafetensorsFile> io;
};

Golden ReadGolden(const std::string& name) {
  auto io = SafetensorsFile::Open(kRef + name + "_io.safetensors");
  EXPECT_TRUE(io.ok()) << io.status();
  Golden g;
  g.io = std::move(*io);
  g.img1 = *ReadTensor(*g.io, "img1");
  g.img2 = *ReadTensor(*g.io, "img2");
  return g;
}

// Runs the model on the golden pair and checks the four outputs (and, to find
// the first layer that differs, the intermediates).
void CheckGolden(Dust3rImpl& model, const Golden& g, const std::string& cfg) {
  torch::NoGradGuard no_grad;
  model.eval();
  std::map<std::string, torch::Tensor> trace;
  Dust3rOutput out = model.forward(g.img1, g.img2, &trace);
  for (const auto& name : g.io->names()) {
    if (name.rfind("dbg_", 0) != 0 || name == "dbg_pos") continue;
    std::string key = name;
    if (name == "dbg_head1_raw" || name == "dbg_head2_raw") key = name.substr(4);
    auto it = trace.find(key);
    if (it == trace.end()) continue;
    auto want = *ReadTensor(*g.io, name);
    if (want.sizes() != it->second.sizes()) continue;  // linear head: raw before pixel_shuffle
    EXPECT_LT(MaxAbsDiff(it->second, want), 1e-4) << cfg << " first differs at " << name;
  }
  EXPECT_TRUE(torch::equal(trace.at("dbg_pos"), *ReadTensor(*g.io, "dbg_pos")));
  const std::vector<std::pair<std::string, torch::Tensor>> outs = {
      {"pred1_pts3d", out.pts3d1},
      {"pred1_conf", out.conf1},
      {"pred2_pts3d_in_other_view", out.pts3d2},
      {"pred2_conf", out.conf2}};
  for (const auto& [name, t] : outs) {
    double d = MaxAbsDiff(t, *ReadTensor(*g.io, name));
    double d64 = MaxAbsDiff(t, *ReadTensor(*g.io, name + "_f64"));
    std::cout << "[golden " << cfg << "] " << name << " max abs diff " << d
              << " (vs float64 replay " << d64 << ")\n";
    EXPECT_LT(d, 1e-4) << cfg << " " << name;
  }
}

TEST(Dust3rConfigTest, ReadsReferenceConfigWithInfinities) {
  auto c = Dust3rConfig::FromJsonFile(kRef + "A_config.json");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->enc_embed_dim, 96);
  EXPECT_EQ(c->dec_depth, 2);
  EXPECT_EQ(c->head_type, HeadType::kLinear);
  EXPECT_TRUE(std::isinf(c->depth_mode.vmin) && c->depth_mode.vmin < 0);
  EXPECT_EQ(c->conf_mode.vmin, 1.0);
  EXPECT_DOUBLE_EQ(c->rope_freq(), 100.0);
  // Round trip through our own JSON.
  auto again = Dust3rConfig::FromJson(c->ToJson());
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->ToJson(), c->ToJson());
}

TEST(Dust3rConfigTest, RejectsBadConfigs) {
  EXPECT_FALSE(Dust3rConfig::FromJson("{\"enc_depht\": 2}").ok());  // typo
  EXPECT_FALSE(Dust3rConfig::FromJson("{\"head_type\": \"dpt\", \"dec_depth\": 4}").ok());
  EXPECT_FALSE(Dust3rConfig::FromJson("{\"pos_embed\": \"cosine\"}").ok());
  EXPECT_FALSE(Dust3rConfig::FromJson("{\"enc_embed_dim\": 100, \"enc_num_heads\": 3}").ok());
  EXPECT_FALSE(Dust3rConfig::FromJson("not json").ok());
}

TEST(Dust3rGoldenTest, ConfigAMatchesOfficialOutputs) {
  torch::set_num_threads(1);
  auto c = Dust3rConfig::FromJsonFile(kRef + "A_config.json");
  ASSERT_TRUE(c.ok()) << c.status();
  Dust3rImpl model(*c);
  Status st = LoadCheckpoint(model, kRef + "A_weights.safetensors");
  ASSERT_TRUE(st.ok()) << st;
  EXPECT_EQ(model.named_parameters().size(), 133u);
  CheckGolden(model, ReadGolden("A"), "A");
}

TEST(Dust3rGoldenTest, ConfigBFromHashSpecMatchesOfficialOutputs) {
  torch::set_num_threads(1);
  auto c = Dust3rConfig::FromJsonFile(kRef + "B_config.json");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->dpt_hooks(), (std::vector<int>{0, 5, 7, 10}));
  auto spec = ReadHashGenSpec(kRef + "B_weights_spec.json");
  ASSERT_TRUE(spec.ok()) << spec.status();
  Dust3rImpl model(*c);
  auto params = model.named_parameters();
  ASSERT_EQ(spec->size(), params.size());  // 649 state_dict entries
  torch::NoGradGuard no_grad;
  std::vector<float> values;
  for (const auto& t : *spec) {
    ASSERT_EQ(Fnv1a64(t.generated_from), t.seed) << t.name;
    GenerateHashTensor(t, &values);
    double sum = 0;
    for (float v : values) sum += v;
    ASSERT_DOUBLE_EQ(sum, t.check_sum) << t.name;
    for (size_t i = 0; i < t.check_first4.size(); ++i) ASSERT_EQ(values[i], t.check_first4[i]);
    ASSERT_TRUE(params.contains(t.name)) << t.name;
    auto& p = params[t.name];
    ASSERT_EQ(std::vector<int64_t>(p.sizes().begin(), p.sizes().end()), t.shape) << t.name;
    p.copy_(torch::from_blob(values.data(), p.sizes(), torch::kFloat));
  }
  CheckGolden(model, ReadGolden("B"), "B");
}

TEST(Dust3rShapeTest, ReleasedConfigHasOfficialKeysAndShapes) {
  Dust3rImpl model(Dust3rConfig::ViTLarge512Dpt(), torch::TensorOptions().device(torch::kMeta));
  std::ifstream tsv(kRef + "dust3r_vitl512_dpt_keys.tsv");
  ASSERT_TRUE(tsv.good());
  std::map<std::string, std::string> want;
  std::string line;
  while (std::getline(tsv, line)) {
    std::istringstream ss(line);
    std::string key, shape, dtype;
    std::getline(ss, key, '\t');
    std::getline(ss, shape, '\t');
    std::getline(ss, dtype, '\t');
    EXPECT_EQ(dtype, "float32");
    want[key] = shape;
  }
  ASSERT_EQ(want.size(), 1009u);
  std::map<std::string, std::string> got;
  for (const auto& kv : model.named_parameters()) {
    std::string s = "[";
    for (int64_t i = 0; i < kv.value().dim(); ++i) {
      s += (i ? ", " : "") + std::to_string(kv.value().size(i));
    }
    got[kv.key()] = s + "]";
    EXPECT_EQ(kv.value().device().type(), torch::kMeta);
  }
  EXPECT_EQ(got, want);
  int64_t unique = 0;
  for (const auto& p : model.UniqueParameters()) unique += p.numel();
  EXPECT_EQ(unique, 571171208);  // dust3r_vitl512_dpt_counts.json total_parameters
}

class CheckpointErrorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto c = Dust3rConfig::FromJsonFile(kRef + "A_config.json");
    ASSERT_TRUE(c.ok());
    config_ = *c;
    auto f = SafetensorsFile::Open(kRef + "A_weights.safetensors");
    ASSERT_TRUE(f.ok());
    for (const auto& n : (*f)->names()) tensors_.emplace_back(n, *ReadTensor(**f, n));
    dir_ = TempDir();
  }
  std::string Write(const std::string& name,
                    const std::vector<std::pair<std::string, torch::Tensor>>& t) {
    std::string path = dir_ + "/" + name;
    EXPECT_TRUE(WriteTensors(path, t).ok());
    return path;
  }
  Dust3rConfig config_;
  std::vector<std::pair<std::string, torch::Tensor>> tensors_;
  std::string dir_;
};

TEST_F(CheckpointErrorTest, MissingKeyIsNamed) {
  auto t = tensors_;
  t.erase(std::remove_if(t.begin(), t.end(),
                         [](auto& kv) { return kv.first == "enc_blocks.1.attn.proj.bias"; }),
          t.end());
  Dust3rImpl model(config_);
  Status st = LoadCheckpoint(model, Write("missing.safetensors", t));
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("missing keys: enc_blocks.1.attn.proj.bias"), std::string::npos)
      << st;
}

TEST_F(CheckpointErrorTest, ExtraKeyIsNamed) {
  auto t = tensors_;
  t.emplace_back("enc_blocks.7.attn.qkv.weight", torch::zeros({3, 3}));
  Dust3rImpl model(config_);
  Status st = LoadCheckpoint(model, Write("extra.safetensors", t));
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("unexpected keys: enc_blocks.7.attn.qkv.weight"), std::string::npos)
      << st;
}

TEST_F(CheckpointErrorTest, WrongShapeIsNamed) {
  auto t = tensors_;
  for (auto& kv : t) {
    if (kv.first == "decoder_embed.weight") kv.second = torch::zeros({64, 95});
  }
  Dust3rImpl model(config_);
  Status st = LoadCheckpoint(model, Write("shape.safetensors", t));
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("decoder_embed.weight [64, 95] (model [64, 96])"),
            std::string::npos)
      << st;
}

TEST_F(CheckpointErrorTest, TruncatedAndCorruptFilesAreErrors) {
  auto bytes = ReadFile(kRef + "A_weights.safetensors");
  ASSERT_TRUE(bytes.ok());
  Dust3rImpl model(config_);
  for (size_t cut : {size_t{0}, size_t{5}, size_t{100}, bytes->size() / 2, bytes->size() - 1}) {
    std::string path = dir_ + "/cut.safetensors";
    ASSERT_TRUE(WriteFileAtomic(path, bytes->substr(0, cut)).ok());
    EXPECT_FALSE(LoadCheckpoint(model, path).ok()) << cut;
  }
  std::string garbage = *bytes;
  for (size_t i = 8; i < 64 && i < garbage.size(); ++i) garbage[i] = '\xff';
  ASSERT_TRUE(WriteFileAtomic(dir_ + "/garbage.safetensors", garbage).ok());
  EXPECT_FALSE(LoadCheckpoint(model, dir_ + "/garbage.safetensors").ok());
  EXPECT_FALSE(LoadCheckpoint(model, dir_ + "/does_not_exist.safetensors").ok());
}

TEST_F(CheckpointErrorTest, SaveLoadRoundTripAndConfigFromMetadata) {
  Dust3rImpl model(config_);
  ASSERT_TRUE(LoadCheckpoint(model, kRef + "A_weights.safetensors").ok());
  std::string path = dir_ + "/roundtrip.safetensors";
  ASSERT_TRUE(SaveCheckpoint(model, path).ok());
  auto loaded = LoadModel(path, "", "cpu");
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  auto a = model.named_parameters();
  for (const auto& kv : (*loaded)->named_parameters()) {
    EXPECT_TRUE(torch::equal(kv.value(), a[kv.key()])) << kv.key();
  }
}

}  // namespace
}  // namespace fleetcal::model
