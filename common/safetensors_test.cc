#include "common/safetensors.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "common/fs.h"
#include "tests/testdata.h"

namespace fleetcal {
namespace {

std::string MakeFile() {
  SafetensorsWriter w;
  std::vector<float> a = {1.5f, -2.f, 3.25f, 0.f, 5.f, 6.f};
  w.AddF32("a", {2, 3}, a.data());
  std::vector<uint16_t> h = {FloatToHalf(0.5f), FloatToHalf(-1.25f)};
  w.Add("h", DType::kF16, {2}, h.data(), 4);
  int64_t i = 42;
  w.Add("i", DType::kI64, {}, &i, 8);
  w.SetMetadata("rank", "16");
  auto bytes = w.Serialize();
  EXPECT_TRUE(bytes.ok());
  return *bytes;
}

TEST(SafetensorsTest, RoundTrip) {
  auto f = SafetensorsFile::FromBytes(MakeFile());
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_EQ((*f)->names(), (std::vector<std::string>{"a", "h", "i"}));
  auto a = (*f)->ReadF32("a", {2, 3});
  ASSERT_TRUE(a.ok());
  EXPECT_EQ((*a)[2], 3.25f);
  auto h = (*f)->ReadF32("h");
  ASSERT_TRUE(h.ok());
  EXPECT_EQ((*h)[1], -1.25f);
  EXPECT_EQ((*f)->metadata().at("rank"), "16");
  EXPECT_EQ((*f)->ReadF32("a", {3, 2}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ((*f)->Get("missing").status().code(), StatusCode::kNotFound);
  EXPECT_FALSE((*f)->ReadF32("i").ok());
}

TEST(SafetensorsTest, EveryTruncationIsAnErrorNotACrash) {
  std::string full = MakeFile();
  for (size_t n = 0; n < full.size(); ++n) {
    auto f = SafetensorsFile::FromBytes(full.substr(0, n));
    EXPECT_FALSE(f.ok()) << "truncated to " << n;
  }
}

TEST(SafetensorsTest, CorruptHeadersAreDataLoss) {
  auto with_header = [](const std::string& h) {
    std::string out(8, '\0');
    uint64_t n = h.size();
    std::memcpy(out.data(), &n, 8);
    return out + h + std::string(16, '\0');
  };
  const char* bad[] = {
      "not json",
      "[1,2]",
      R"({"x":{"dtype":"F32","shape":[2],"data_offsets":[0,100]}})",
      R"({"x":{"dtype":"F32","shape":[-1],"data_offsets":[0,4]}})",
      R"({"x":{"dtype":"Q7","shape":[1],"data_offsets":[0,4]}})",
      R"({"x":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})",
      R"({"x":{"dtype":"F32","shape":[1],"data_offsets":[8,4]}})",
      R"({"x":{"dtype":"F32","shape":[1]}})",
      R"({"__metadata__":{"a":1}})",
      R"({"x":{"dtype":"F32","shape":[4294967296,4294967296],"data_offsets":[0,4]}})",
  };
  for (const char* h : bad) {
    auto f = SafetensorsFile::FromBytes(with_header(h));
    ASSERT_FALSE(f.ok()) << h;
    EXPECT_EQ(f.status().code(), StatusCode::kDataLoss) << h;
  }
}

TEST(SafetensorsTest, HalfConversionRoundTripsAllHalves) {
  for (uint32_t h = 0; h < 0x10000; ++h) {
    float f = HalfToFloat(static_cast<uint16_t>(h));
    if (std::isnan(f)) continue;
    EXPECT_EQ(FloatToHalf(f), h) << h;
  }
  EXPECT_EQ(HalfToFloat(FloatToHalf(1e-8f)), 0.f);
  EXPECT_TRUE(std::isinf(HalfToFloat(FloatToHalf(1e6f))));
}

TEST(SafetensorsTest, OpensOfficialReferenceFile) {
  auto f = SafetensorsFile::Open(testdata::Dust3rReferenceDir() + "A_io.safetensors");
  ASSERT_TRUE(f.ok()) << f.status();
  auto img = (*f)->Get("img1");
  ASSERT_TRUE(img.ok());
  EXPECT_EQ(img->shape, (std::vector<int64_t>{1, 3, 48, 64}));
  EXPECT_EQ(SafetensorsFile::Open("no/such.safetensors").status().code(), StatusCode::kNotFound);
}

TEST(SafetensorsTest, WriteFileIsAtomicAndReadable) {
  std::string dir = testing::TempDir() + "/st_write";
  ASSERT_TRUE(MakeDirs(dir).ok());
  SafetensorsWriter w;
  float x = 7.f;
  w.AddF32("x", {1}, &x);
  ASSERT_TRUE(w.WriteFile(dir + "/x.safetensors").ok());
  auto f = SafetensorsFile::Open(dir + "/x.safetensors");
  ASSERT_TRUE(f.ok());
  EXPECT_EQ((*(*f)->ReadF32("x"))[0], 7.f);
}

}  // namespace
}  // namespace fleetcal
