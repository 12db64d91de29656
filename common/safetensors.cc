#include "common/safetensors.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <limits>

#include <nlohmann/json.hpp>

#include "common/fs.h"

namespace fleetcal {

namespace {
constexpr uint64_t kMaxHeaderBytes = 100ull << 20;  // the format's own limit

struct DTypeInfo {
  DType dtype;
  const char* name;
  size_t size;
};
constexpr DTypeInfo kDTypes[] = {
    {DType::kF64, "F64", 8}, {DType::kF32, "F32", 4}, {DType::kF16, "F16", 2},
    {DType::kBF16, "BF16", 2}, {DType::kI64, "I64", 8}, {DType::kI32, "I32", 4},
    {DType::kI16, "I16", 2}, {DType::kI8, "I8", 1}, {DType::kU8, "U8", 1},
    {DType::kBool, "BOOL", 1},
};
}  // namespace

const char* DTypeName(DType dtype) {
  for (const auto& d : kDTypes)
    if (d.dtype == dtype) return d.name;
  return "?";
}

StatusOr<DType> ParseDType(const std::string& name) {
  for (const auto& d : kDTypes)
    if (name == d.name) return d.dtype;
  return InvalidArgument("unknown safetensors dtype '" + name + "'");
}

size_t DTypeSize(DType dtype) {
  for (const auto& d : kDTypes)
    if (d.dtype == dtype) return d.size;
  return 0;
}

int64_t TensorView::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

float HalfToFloat(uint16_t h) {
  uint32_t sign = (h & 0x8000u) << 16;
  uint32_t exp = (h >> 10) & 0x1f;
  uint32_t mant = h & 0x3ffu;
  uint32_t bits;
  if (exp == 0) {
    if (mant == 0) {
      bits = sign;
    } else {  // subnormal: renormalize
      exp = 127 - 15 + 1;
      while ((mant & 0x400u) == 0) {
        mant <<= 1;
        --exp;
      }
      mant &= 0x3ffu;
      bits = sign | (exp << 23) | (mant << 13);
    }
  } else if (exp == 31) {
    bits = sign | 0x7f800000u | (mant << 13);
  } else {
    bits = sign | ((exp + 127 - 15) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

uint16_t FloatToHalf(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  uint32_t sign = (x >> 16) & 0x8000u;
  uint32_t absx = x & 0x7fffffffu;
  if (absx >= 0x7f800000u) {  // inf or nan
    return static_cast<uint16_t>(sign | 0x7c00u | (absx > 0x7f800000u ? 0x200u : 0));
  }
  if (absx >= 0x477ff000u) return static_cast<uint16_t>(sign | 0x7c00u);  // overflow -> inf
  if (absx < 0x38800000u) {  // subnormal or zero in half
    if (absx < 0x33000000u) return static_cast<uint16_t>(sign);
    uint32_t mant = (absx & 0x7fffffu) | 0x800000u;
    int shift = 113 - static_cast<int>(absx >> 23) + 13;
    uint32_t half = mant >> shift;
    uint32_t rem = mant & ((1u << shift) - 1);
    uint32_t halfway = 1u << (shift - 1);
    if (rem > halfway || (rem == halfway && (half & 1))) ++half;
    return static_cast<uint16_t>(sign | half);
  }
  uint32_t half = ((absx >> 13) - (112u << 10));
  uint32_t rem = absx & 0x1fffu;
  if (rem > 0x1000u || (rem == 0x1000u && (half & 1))) ++half;  // round to nearest even
  return static_cast<uint16_t>(sign | half);
}

float BF16ToFloat(uint16_t h) {
  uint32_t bits = static_cast<uint32_t>(h) << 16;
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

StatusOr<std::unique_ptr<SafetensorsFile>> SafetensorsFile::Open(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return NotFound("cannot open safetensors file " + path + ": " + std::strerror(errno));
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    ::close(fd);
    return IoError("cannot stat " + path);
  }
  std::unique_ptr<SafetensorsFile> file(new SafetensorsFile());
  file->path_ = path;
  file->size_ = static_cast<size_t>(st.st_size);
  if (file->size_ > 0) {
    void* m = ::mmap(nullptr, file->size_, PROT_READ, MAP_PRIVATE, fd, 0);
    if (m == MAP_FAILED) {
      ::close(fd);
      return IoError("cannot map " + path + ": " + std::strerror(errno));
    }
    file->mapping_ = m;
    file->base_ = static_cast<const uint8_t*>(m);
  }
  ::close(fd);
  RETURN_IF_ERROR(file->Parse());
  return file;
}

StatusOr<std::unique_ptr<SafetensorsFile>> SafetensorsFile::FromBytes(std::string bytes,
                                                                      const std::string& what) {
  std::unique_ptr<SafetensorsFile> file(new SafetensorsFile());
  file->path_ = what;
  file->owned_ = std::move(bytes);
  file->base_ = reinterpret_cast<const uint8_t*>(file->owned_.data());
  file->size_ = file->owned_.size();
  RETURN_IF_ERROR(file->Parse());
  return file;
}

SafetensorsFile::~SafetensorsFile() {
  if (mapping_ != nullptr) ::munmap(mapping_, size_);
}

Status SafetensorsFile::Parse() {
  auto bad = [&](const std::string& why) {
    return DataLoss("safetensors file " + path_ + " is corrupt or truncated: " + why);
  };
  if (size_ < 8) return bad("shorter than the 8-byte header length");
  uint64_t header_len = 0;
  std::memcpy(&header_len, base_, 8);  // little-endian on every platform we build for
  if (header_len > kMaxHeaderBytes) return bad("header length " + std::to_string(header_len) + " too large");
  if (8 + header_len > size_) return bad("header runs past the end of the file");
  const char* hdr = reinterpret_cast<const char*>(base_ + 8);
  auto header = nlohmann::json::parse(hdr, hdr + header_len, nullptr, /*allow_exceptions=*/false);
  if (header.is_discarded() || !header.is_object()) return bad("header is not a JSON object");
  const uint64_t data_size = size_ - 8 - header_len;
  const uint8_t* data = base_ + 8 + header_len;
  std::vector<std::pair<uint64_t, std::string>> order;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const auto& v = it.value();
    if (name == "__metadata__") {
      if (!v.is_object()) return bad("__metadata__ is not an object");
      for (auto m = v.begin(); m != v.end(); ++m) {
        if (!m.value().is_string()) return bad("__metadata__ value of '" + m.key() + "' is not a string");
        metadata_[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    if (!v.is_object() || !v.contains("dtype") || !v.contains("shape") || !v.contains("data_offsets"))
      return bad("tensor '" + name + "' lacks dtype, shape or data_offsets");
    if (!v["dtype"].is_string()) return bad("tensor '" + name + "' dtype is not a string");
    auto dtype = ParseDType(v["dtype"].get<std::string>());
    if (!dtype.ok()) return bad("tensor '" + name + "': " + dtype.status().message());
    TensorView t;
    t.dtype = *dtype;
    if (!v["shape"].is_array()) return bad("tensor '" + name + "' shape is not an array");
    uint64_t numel = 1;
    for (const auto& d : v["shape"]) {
      if (!d.is_number_unsigned()) return bad("tensor '" + name + "' has a non-integer or negative dimension");
      uint64_t dim = d.get<uint64_t>();
      if (dim != 0 && numel > std::numeric_limits<uint64_t>::max() / dim / 8)
        return bad("tensor '" + name + "' shape overflows");
      numel *= dim;
      t.shape.push_back(static_cast<int64_t>(dim));
    }
    const auto& off = v["data_offsets"];
    if (!off.is_array() || off.size() != 2 || !off[0].is_number_unsigned() || !off[1].is_number_unsigned())
      return bad("tensor '" + name + "' data_offsets is not [begin, end]");
    uint64_t begin = off[0].get<uint64_t>(), end = off[1].get<uint64_t>();
    if (begin > end || end > data_size)
      return bad("tensor '" + name + "' data_offsets [" + std::to_string(begin) + ", " +
                 std::to_string(end) + "] out of the " + std::to_string(data_size) + " data bytes");
    if (end - begin != numel * DTypeSize(t.dtype))
      return bad("tensor '" + name + "' has " + std::to_string(end - begin) + " bytes, its shape needs " +
                 std::to_string(numel * DTypeSize(t.dtype)));
    t.data = data + begin;
    t.bytes = end - begin;
    tensors_[name] = t;
    order.emplace_back(begin, name);
  }
  std::sort(order.begin(), order.end());
  for (auto& [b, n] : order) names_.push_back(n);
  return Status::Ok();
}

StatusOr<TensorView> SafetensorsFile::Get(const std::string& name) const {
  auto it = tensors_.find(name);
  if (it == tensors_.end()) return NotFound("tensor '" + name + "' not in " + path_);
  return it->second;
}

static std::string ShapeString(const std::vector<int64_t>& s) {
  std::string out = "[";
  for (size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
  return out + "]";
}

StatusOr<std::vector<float>> SafetensorsFile::ReadF32(const std::string& name,
                                                      const std::vector<int64_t>& expected_shape) const {
  ASSIGN_OR_RETURN(TensorView t, Get(name));
  if (!expected_shape.empty() && t.shape != expected_shape)
    return InvalidArgument("tensor '" + name + "' in " + path_ + " has shape " + ShapeString(t.shape) +
                           ", expected " + ShapeString(expected_shape));
  std::vector<float> out(static_cast<size_t>(t.numel()));
  switch (t.dtype) {
    case DType::kF32:
      std::memcpy(out.data(), t.data, t.bytes);
      break;
    case DType::kF64:
      for (size_t i = 0; i < out.size(); ++i) {
        double d;
        std::memcpy(&d, t.data + 8 * i, 8);
        out[i] = static_cast<float>(d);
      }
      break;
    case DType::kF16:
    case DType::kBF16:
      for (size_t i = 0; i < out.size(); ++i) {
        uint16_t h;
        std::memcpy(&h, t.data + 2 * i, 2);
        out[i] = t.dtype == DType::kF16 ? HalfToFloat(h) : BF16ToFloat(h);
      }
      break;
    default:
      return InvalidArgument("tensor '" + name + "' in " + path_ + " is " + DTypeName(t.dtype) +
                             ", not a floating-point tensor");
  }
  return out;
}

void SafetensorsWriter::Add(const std::string& name, DType dtype, std::vector<int64_t> shape,
                            const void* data, size_t bytes) {
  entries_.push_back({name, dtype, std::move(shape),
                      std::string(static_cast<const char*>(data), bytes)});
}

void SafetensorsWriter::AddF32(const std::string& name, std::vector<int64_t> shape, const float* data) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  Add(name, DType::kF32, std::move(shape), data, static_cast<size_t>(n) * 4);
}

StatusOr<std::string> SafetensorsWriter::Serialize() const {
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!metadata_.empty()) {
    nlohmann::ordered_json meta = nlohmann::ordered_json::object();
    for (const auto& [k, v] : metadata_) meta[k] = v;
    header["__metadata__"] = meta;
  }
  uint64_t offset = 0;
  for (const auto& e : entries_) {
    uint64_t numel = 1;
    for (int64_t d : e.shape) {
      if (d < 0) return InvalidArgument("tensor '" + e.name + "' has a negative dimension");
      numel *= static_cast<uint64_t>(d);
    }
    if (numel * DTypeSize(e.dtype) != e.bytes.size())
      return InvalidArgument("tensor '" + e.name + "' has " + std::to_string(e.bytes.size()) +
                             " bytes but its shape needs " + std::to_string(numel * DTypeSize(e.dtype)));
    if (header.contains(e.name)) return InvalidArgument("tensor '" + e.name + "' added twice");
    header[e.name] = {{"dtype", DTypeName(e.dtype)},
                      {"shape", e.shape},
                      {"data_offsets", {offset, offset + e.bytes.size()}}};
    offset += e.bytes.size();
  }
  std::string h = header.dump();
  while ((8 + h.size()) % 8 != 0) h.push_back(' ');  // align data to 8 bytes, as the reference writer does
  std::string out;
  out.reserve(8 + h.size() + offset);
  uint64_t n = h.size();
  out.append(reinterpret_cast<const char*>(&n), 8);
  out += h;
  for (const auto& e : entries_) out += e.bytes;
  return out;
}

Status SafetensorsWriter::WriteFile(const std::string& path) const {
  ASSIGN_OR_RETURN(std::string bytes, Serialize());
  return WriteFileAtomic(path, bytes);
}

}  // namespace fleetcal
