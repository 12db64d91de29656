#include "jobs/data/tfrecord.h"

#include <algorithm>
#include <array>
#include <cstring>
#include <fstream>
#include <sstream>

namespace fleetcal::data {
namespace {

std::array<uint32_t, 256> MakeTable() {
  std::array<uint32_t, 256> t{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78U : c >> 1;  // reflected Castagnoli
    t[i] = c;
  }
  return t;
}

uint64_t Le64(const unsigned char* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
uint32_t Le32(const unsigned char* p) { return uint32_t(p[0]) | uint32_t(p[1]) << 8 | uint32_t(p[2]) << 16 | uint32_t(p[3]) << 24; }
void PutLe(std::string* s, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) s->push_back(char((v >> (8 * i)) & 0xFF));
}

// A Waymo segment is ~200 records of ~5 MB; refuse absurd lengths from a
// corrupt header instead of trying to allocate them.
constexpr uint64_t kMaxRecord = 1ULL << 31;

}  // namespace

uint32_t Crc32c(const void* data, size_t size) {
  static const std::array<uint32_t, 256> table = MakeTable();
  const auto* p = static_cast<const unsigned char*>(data);
  uint32_t c = 0xFFFFFFFFU;
  for (size_t i = 0; i < size; ++i) c = table[(c ^ p[i]) & 0xFF] ^ (c >> 8);
  return c ^ 0xFFFFFFFFU;
}

uint32_t MaskCrc(uint32_t crc) { return ((crc >> 15) | (crc << 17)) + 0xa282ead8U; }

StatusOr<std::unique_ptr<TFRecordReader>> TFRecordReader::Open(const std::string& path) {
  auto in = std::make_unique<std::ifstream>(path, std::ios::binary | std::ios::ate);
  if (!*in) return NotFound(path + ": cannot open TFRecord file");
  const std::streamoff size = in->tellg();
  in->seekg(0);
  if (size < 0 || !*in) return IoError(path + ": cannot read TFRecord file (not a regular file?)");
  return std::unique_ptr<TFRecordReader>(new TFRecordReader(path, std::move(in), uint64_t(size)));
}

std::unique_ptr<TFRecordReader> TFRecordReader::FromBytes(std::string bytes, const std::string& name) {
  const uint64_t size = bytes.size();
  return std::unique_ptr<TFRecordReader>(
      new TFRecordReader(name, std::make_unique<std::istringstream>(std::move(bytes)), size));
}

StatusOr<bool> TFRecordReader::Next(std::string* record) {
  unsigned char header[12];
  in_->read(reinterpret_cast<char*>(header), 12);
  const std::streamsize got = in_->gcount();
  const std::string where = path_ + ": record " + std::to_string(count_) + " at byte " + std::to_string(offset_);
  if (got == 0 && in_->eof()) return false;
  if (got != 12) return DataLoss(where + ": truncated record header");
  const uint64_t length = Le64(header);
  if (MaskCrc(Crc32c(header, 8)) != Le32(header + 8)) return DataLoss(where + ": length checksum mismatch");
  if (length > kMaxRecord) return DataLoss(where + ": implausible record length " + std::to_string(length));
  // Checked before the buffer is sized: a corrupt length must not allocate.
  const uint64_t left = size_ - std::min<uint64_t>(size_, offset_ + 12);
  if (length > left) {
    return DataLoss(where + ": truncated record data (length " + std::to_string(length) + ", " +
                    std::to_string(left) + " bytes left)");
  }
  record->resize(size_t(length));
  in_->read(record->data(), std::streamsize(length));
  if (uint64_t(in_->gcount()) != length) return DataLoss(where + ": truncated record data");
  unsigned char footer[4];
  in_->read(reinterpret_cast<char*>(footer), 4);
  if (in_->gcount() != 4) return DataLoss(where + ": truncated record (no data checksum)");
  if (MaskCrc(Crc32c(record->data(), record->size())) != Le32(footer))
    return DataLoss(where + ": data checksum mismatch");
  offset_ += 16 + length;
  ++count_;
  return true;
}

std::string EncodeTFRecord(const std::string& data) {
  std::string out;
  PutLe(&out, data.size(), 8);
  PutLe(&out, MaskCrc(Crc32c(out.data(), 8)), 4);
  out += data;
  PutLe(&out, MaskCrc(Crc32c(data.data(), data.size())), 4);
  return out;
}

}  // namespace fleetcal::data
