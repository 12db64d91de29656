// safetensors files: an 8-byte little-endian header length, a JSON header
// {name: {dtype, shape, data_offsets}, "__metadata__": {str: str}}, then raw
// little-endian data. Reading maps the file (no copy); every offset, shape and
// dtype is checked against the file size so a corrupt or truncated file is a
// Status, never a crash.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"

namespace fleetcal {

enum class DType { kF64, kF32, kF16, kBF16, kI64, kI32, kI16, kI8, kU8, kBool };

const char* DTypeName(DType dtype);  // "F32", ... as safetensors spells them
StatusOr<DType> ParseDType(const std::string& name);
size_t DTypeSize(DType dtype);

// One tensor of a file being read: a view into the mapped bytes.
struct TensorView {
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;
  const uint8_t* data = nullptr;  // valid while the SafetensorsFile lives
  size_t bytes = 0;
  int64_t numel() const;
};

class SafetensorsFile {
 public:
  // Maps and validates `path`. Errors name the file and what is wrong.
  static StatusOr<std::unique_ptr<SafetensorsFile>> Open(const std::string& path);
  // Validates an in-memory buffer (copied into the object).
  static StatusOr<std::unique_ptr<SafetensorsFile>> FromBytes(std::string bytes,
                                                              const std::string& what = "buffer");
  ~SafetensorsFile();
  SafetensorsFile(const SafetensorsFile&) = delete;
  SafetensorsFile& operator=(const SafetensorsFile&) = delete;

  // Tensor names in file order of their data offsets.
  const std::vector<std::string>& names() const { return names_; }
  bool Has(const std::string& name) const { return tensors_.count(name) > 0; }
  StatusOr<TensorView> Get(const std::string& name) const;
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const std::string& path() const { return path_; }

  // Copies a tensor out as float32 (from F32, F16, BF16 or F64), checking the shape
  // when `expected_shape` is not empty.
  StatusOr<std::vector<float>> ReadF32(const std::string& name,
                                       const std::vector<int64_t>& expected_shape = {}) const;

 private:
  SafetensorsFile() = default;
  Status Parse();

  std::string path_;
  const uint8_t* base_ = nullptr;
  size_t size_ = 0;
  void* mapping_ = nullptr;  // mmap'd region or null when owned_ holds the bytes
  std::string owned_;
  std::vector<std::string> names_;
  std::map<std::string, TensorView> tensors_;
  std::map<std::string, std::string> metadata_;
};

// Builds a safetensors file. Tensors are written in the order they were added.
class SafetensorsWriter {
 public:
  void Add(const std::string& name, DType dtype, std::vector<int64_t> shape, const void* data,
           size_t bytes);
  void AddF32(const std::string& name, std::vector<int64_t> shape, const float* data);
  void SetMetadata(const std::string& key, const std::string& value) { metadata_[key] = value; }
  // The whole file as bytes.
  StatusOr<std::string> Serialize() const;
  // Writes to `path` durably: temporary name, fsync, rename.
  Status WriteFile(const std::string& path) const;

 private:
  struct Entry {
    std::string name;
    DType dtype;
    std::vector<int64_t> shape;
    std::string bytes;
  };
  std::vector<Entry> entries_;
  std::map<std::string, std::string> metadata_;
};

// IEEE half <-> float conversions (used for fp16 adapters).
float HalfToFloat(uint16_t h);
uint16_t FloatToHalf(float f);
float BF16ToFloat(uint16_t h);

}  // namespace fleetcal
