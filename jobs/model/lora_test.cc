// LoRA adapters: identity at B = 0, merge/unmerge, the released configuration's
// adapter size, adapter files (PEFT names, fp16/fp32, hash check, corruption),
// and pre-processing.
#include <unistd.h>

#include <cstring>
#include <filesystem>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "common/fs.h"
#include "common/safetensors.h"
#include "common/sha256.h"
#include "jobs/model/dust3r.h"
#include "jobs/model/inference.h"
#include "jobs/model/lora.h"
#include "jobs/model/tensor_io.h"
#include "tests/testdata.h"

namespace fleetcal::model {
namespace {

const std::string kRef = testdata::Dust3rReferenceDir();

std::string TempDir() {
  auto dir = std::filesystem::temp_directory_path() /
             ("fleetcal_lora_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  return dir.string();
}

std::shared_ptr<Dust3rImpl> ModelA() {
  auto c = Dust3rConfig::FromJsonFile(kRef + "A_config.json");
  EXPECT_TRUE(c.ok());
  auto m = std::make_shared<Dust3rImpl>(*c);
  EXPECT_TRUE(LoadCheckpoint(*m, kRef + "A_weights.safetensors").ok());
  m->eval();
  return m;
}

struct Pair {
  torch::Tensor img1, img2;
};

Pair GoldenPair() {
  auto io = SafetensorsFile::Open(kRef + "A_io.safetensors");
  EXPECT_TRUE(io.ok());
  return {*ReadTensor(**io, "img1"), *ReadTensor(**io, "img2")};
}

Dust3rOutput Forward(Dust3rImpl& m, const Pair& p) {
  torch::NoGradGuard no_grad;
  return m.forward(p.img1, p.img2);
}

double MaxDiff(const Dust3rOutput& a, const Dust3rOutput& b) {
  double d = 0;
  d = std::max(d, (a.pts3d1 - b.pts3d1).abs().max().item<double>());
  d = std::max(d, (a.conf1 - b.conf1).abs().max().item<double>());
  d = std::max(d, (a.pts3d2 - b.pts3d2).abs().max().item<double>());
  d = std::max(d, (a.conf2 - b.conf2).abs().max().item<double>());
  return d;
}

bool Equal(const Dust3rOutput& a, const Dust3rOutput& b) {
  return torch::equal(a.pts3d1, b.pts3d1) && torch::equal(a.conf1, b.conf1) &&
         torch::equal(a.pts3d2, b.pts3d2) && torch::equal(a.conf2, b.conf2);
}

// Gives every adapter a non-zero B so that the adapters change the outputs.
void RandomizeB(Dust3rImpl& m, uint64_t seed, double scale = 0.02) {
  torch::manual_seed(seed);
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : LoraParameters(m)) {
    if (name.find("lora_B") != std::string::npos) t.normal_(0.0, scale);
  }
}

TEST(LoraTest, ZeroBLeavesOutputsIdentical) {
  torch::set_num_threads(1);
  auto m = ModelA();
  auto pair = GoldenPair();
  auto before = Forward(*m, pair);
  auto n = ApplyLora(*m, LoraOptions{});
  ASSERT_TRUE(n.ok()) << n.status();
  EXPECT_EQ(*n, 2 * 2 + 2 * 2 * 6);  // enc qkv/proj + two decoders' six attention linears
  for (auto& p : m->parameters()) EXPECT_FALSE(p.requires_grad());
  EXPECT_TRUE(Equal(before, Forward(*m, pair)));
  // The head's proj and the MLPs are not attention linears.
  for (auto& [name, t] : LoraParameters(*m)) {
    EXPECT_EQ(name.find("downstream_head"), std::string::npos) << name;
    EXPECT_EQ(name.find("mlp"), std::string::npos) << name;
    EXPECT_EQ(name.rfind("base_model.model.", 0), 0u) << name;
  }
  EXPECT_FALSE(ApplyLora(*m, LoraOptions{}).ok());  // twice is an error
}

TEST(LoraTest, MergedAndUnmergedAgree) {
  torch::set_num_threads(1);
  auto m = ModelA();
  auto pair = GoldenPair();
  auto base = Forward(*m, pair);
  ASSERT_TRUE(ApplyLora(*m, LoraOptions{}).ok());
  RandomizeB(*m, 3);
  auto unmerged = Forward(*m, pair);
  EXPECT_GT(MaxDiff(base, unmerged), 1e-3);  // the adapter does something
  MergeLora(*m);
  auto merged = Forward(*m, pair);
  EXPECT_LT(MaxDiff(merged, unmerged), 1e-5);
  UnmergeLora(*m);
  EXPECT_LT(MaxDiff(Forward(*m, pair), unmerged), 1e-5);
}

TEST(LoraTest, ReleasedConfigAdapterSize) {
  Dust3rImpl m(Dust3rConfig::ViTLarge512Dpt(), torch::TensorOptions().device(torch::kMeta));
  auto n = ApplyLora(m, LoraOptions{});
  ASSERT_TRUE(n.ok()) << n.status();
  EXPECT_EQ(*n, 192);
  EXPECT_EQ(CountLoraParameters(m), 6488064);
  AdapterInfo info;
  info.base_sha256 = std::string(64, 'a');
  info.scenes = {"segment-0001"};
  auto bytes = SerializeAdapter(m, info);
  ASSERT_TRUE(bytes.ok()) << bytes.status();
  // The file is the tensor data plus the safetensors header (an 8-byte length
  // and the JSON that names every tensor).
  uint64_t header = 0;
  std::memcpy(&header, bytes->data(), 8);
  const uint64_t data = 6488064u * 2;
  std::cout << "[lora] released config rank-16 fp16 adapter: " << bytes->size() << " bytes = "
            << data << " data + " << 8 + header << " header\n";
  EXPECT_EQ(bytes->size(), data + 8 + header);
  // The adapter's "at most 13 MB" holds for the adapter's fp16 values (12,976,128 B)
  // and for the file in MiB. The file cannot be <= 13,000,000 B with one
  // tensor per PEFT key: that leaves 23,872 B for 384 header entries, and the
  // entries' values alone ({"dtype":"F16","shape":[..],"data_offsets":[..]})
  // take 25,628 B before any key name; the PEFT names take another 22,952 B.
  EXPECT_LE(data, 13'000'000u);
  EXPECT_LE(bytes->size(), 13u * 1024 * 1024);
  // No bloat beyond that floor: 48,580 B of tensor entries, the rest is metadata.
  EXPECT_LE(8 + header, 48'588u + 512u);
  info.fp16 = false;
  auto bytes32 = SerializeAdapter(m, info);
  ASSERT_TRUE(bytes32.ok());
  EXPECT_GE(bytes32->size(), 6488064u * 4);
}

class AdapterFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    dir_ = TempDir();
    auto sha = Sha256File(kRef + "A_weights.safetensors");
    ASSERT_TRUE(sha.ok());
    sha_ = *sha;
    model_ = ModelA();
    ASSERT_TRUE(ApplyLora(*model_, LoraOptions{}).ok());
    RandomizeB(*model_, 5);
    pair_ = GoldenPair();
    out_ = Forward(*model_, pair_);
  }
  std::string dir_, sha_;
  std::shared_ptr<Dust3rImpl> model_;
  Pair pair_;
  Dust3rOutput out_;
};

TEST_F(AdapterFileTest, Fp16RoundTripReproducesOutputs) {
  AdapterInfo info{sha_, {"scene-a", "scene-b"}, true};
  const std::string path = dir_ + "/a16.safetensors";
  ASSERT_TRUE(SaveAdapter(*model_, path, info).ok());
  auto file = SafetensorsFile::Open(path);
  ASSERT_TRUE(file.ok());
  EXPECT_TRUE((*file)->Has("base_model.model.enc_blocks.0.attn.qkv.lora_A.weight"));
  EXPECT_TRUE((*file)->Has("base_model.model.dec_blocks2.1.cross_attn.projv.lora_B.weight"));
  EXPECT_EQ((*file)->Get("base_model.model.enc_blocks.0.attn.qkv.lora_A.weight")->dtype,
            DType::kF16);
  EXPECT_EQ((*file)->metadata().at("base_model_sha256"), sha_);
  EXPECT_EQ((*file)->metadata().at("rank"), "16");

  auto fresh = ModelA();
  auto loaded = LoadAdapter(*fresh, path, sha_);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->rank, 16);
  EXPECT_EQ(loaded->scenes, (std::vector<std::string>{"scene-a", "scene-b"}));
  auto got = Forward(*fresh, pair_);
  // The same adapters rounded to fp16 give the same outputs (up to float32 noise)...
  {
    torch::NoGradGuard no_grad;
    for (auto& [name, t] : LoraParameters(*model_)) t.copy_(t.to(torch::kHalf).to(torch::kFloat));
  }
  EXPECT_LT(MaxDiff(got, Forward(*model_, pair_)), 1e-5);
  // ... and the unrounded outputs to fp16 precision.
  EXPECT_LT(MaxDiff(got, out_), 1e-2);
}

TEST_F(AdapterFileTest, Fp32RoundTripIsExact) {
  const std::string path = dir_ + "/a32.safetensors";
  ASSERT_TRUE(SaveAdapter(*model_, path, AdapterInfo{sha_, {}, false}).ok());
  auto fresh = ModelA();
  ASSERT_TRUE(LoadAdapter(*fresh, path, sha_).ok());
  EXPECT_TRUE(Equal(Forward(*fresh, pair_), out_));
}

TEST_F(AdapterFileTest, AdapterForAnotherBaseIsRefused) {
  const std::string path = dir_ + "/other.safetensors";
  ASSERT_TRUE(SaveAdapter(*model_, path, AdapterInfo{std::string(64, 'b'), {}, true}).ok());
  auto fresh = ModelA();
  auto loaded = LoadAdapter(*fresh, path, sha_);
  ASSERT_FALSE(loaded.ok());
  EXPECT_EQ(loaded.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(loaded.status().message().find("refusing"), std::string::npos);
  EXPECT_EQ(fresh->lora_state.rank, 0);  // nothing was applied
}

TEST_F(AdapterFileTest, CorruptOrMismatchedAdapterIsAnError) {
  const std::string path = dir_ + "/ok.safetensors";
  ASSERT_TRUE(SaveAdapter(*model_, path, AdapterInfo{sha_, {}, true}).ok());
  auto bytes = ReadFile(path);
  ASSERT_TRUE(bytes.ok());
  for (size_t cut : {size_t{3}, size_t{64}, bytes->size() - 7}) {
    ASSERT_TRUE(WriteFileAtomic(dir_ + "/cut.safetensors", bytes->substr(0, cut)).ok());
    auto fresh = ModelA();
    EXPECT_FALSE(LoadAdapter(*fresh, dir_ + "/cut.safetensors", sha_).ok()) << cut;
  }
  // An adapter for another target set does not fit a model that has adapters.
  auto other = ModelA();
  LoraOptions qkv_only;
  qkv_only.targets = {"attn.qkv"};
  ASSERT_TRUE(ApplyLora(*other, qkv_only).ok());
  auto st = LoadAdapter(*other, path, sha_);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.status().message().find("unexpected"), std::string::npos) << st.status();
}

TEST(PreprocessTest, NormalizationMatchesOfficialImgNorm) {
  auto io = SafetensorsFile::Open(kRef + "A_io.safetensors");
  ASSERT_TRUE(io.ok());
  auto u8 = *ReadTensor(**io, "img1_u8");  // [H, W, 3] RGB
  auto want = *ReadTensor(**io, "img1");   // [1, 3, H, W]
  EXPECT_TRUE(torch::equal(NormalizeRgb(u8), want[0]));
  // Through OpenCV (BGR in memory), without resizing: 64x48 is already on the grid.
  cv::Mat rgb(48, 64, CV_8UC3, u8.data_ptr<uint8_t>()), bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  PreprocessOptions o;
  o.resize = false;
  auto t = PreprocessImage(bgr, o);
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_TRUE(torch::equal(*t, want[0]));
}

TEST(PreprocessTest, ResizesAndCropsLikeTheOfficialLoader) {
  PreprocessOptions o;  // size 512
  cv::Mat wide(375, 1242, CV_8UC3, cv::Scalar(10, 20, 30));  // KITTI-like
  auto t = PreprocessImage(wide, o);
  ASSERT_TRUE(t.ok()) << t.status();
  // 1242x375 -> 512x155 (round(375 * 512 / 1242)) -> crop to 512x144.
  EXPECT_EQ(t->sizes(), (std::vector<int64_t>{3, 144, 512}));
  cv::Mat square(300, 300, CV_8UC3, cv::Scalar(0, 0, 0));
  auto s = PreprocessImage(square, o);  // upscaled to 512x512, then 4:3 -> 512x384
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s->sizes(), (std::vector<int64_t>{3, 384, 512}));
  EXPECT_NEAR(s->min().item<float>(), -1.0f, 1e-6);
  cv::Mat tall(640, 480, CV_8UC3, cv::Scalar(255, 255, 255));
  auto p = PreprocessImage(tall, o);
  ASSERT_TRUE(p.ok());
  EXPECT_EQ(p->sizes(), (std::vector<int64_t>{3, 512, 384}));
  EXPECT_NEAR(p->max().item<float>(), 1.0f, 1e-6);
  EXPECT_FALSE(PreprocessImage(cv::Mat(), o).ok());
  EXPECT_FALSE(LoadImageForModel("/nonexistent/image.png", o).ok());
}

TEST(InferenceTest, BatchedPairsMatchSinglePairs) {
  torch::set_num_threads(1);
  auto m = ModelA();
  auto pair = GoldenPair();
  std::vector<torch::Tensor> images = {pair.img1[0], pair.img2[0]};
  InferenceOptions o;
  o.batch_size = 2;
  auto preds = InferPairs(*m, images, SymmetricPairs(2), o);
  ASSERT_TRUE(preds.ok()) << preds.status();
  ASSERT_EQ(preds->size(), 2u);
  auto ref = Forward(*m, pair);
  EXPECT_LT((preds->at(0).pts3d_i - ref.pts3d1[0]).abs().max().item<double>(), 1e-5);
  EXPECT_LT((preds->at(0).conf_j - ref.conf2[0]).abs().max().item<double>(), 1e-5);
  EXPECT_EQ(preds->at(1).i, 1);
  // The symmetrized batch (each image encoded once) gives the plain forward's result.
  {
    torch::NoGradGuard no_grad;
    auto i1 = torch::cat({pair.img1, pair.img2}), i2 = torch::cat({pair.img2, pair.img1});
    auto plain = m->forward(i1, i2);
    auto sym = m->ForwardSymmetrized(i1, i2);
    EXPECT_LT(MaxDiff(plain, sym), 1e-5);
    EXPECT_LT((preds->at(1).pts3d_j - plain.pts3d2[1]).abs().max().item<double>(), 1e-5);
  }
  EXPECT_FALSE(InferPairs(*m, images, {{0, 2}}, o).ok());
  o.device = "bogus";
  EXPECT_FALSE(InferPairs(*m, images, {{0, 1}}, o).ok());
}

}  // namespace
}  // namespace fleetcal::model
