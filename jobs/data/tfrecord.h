// TFRecord container: records of [uint64 length][uint32 masked CRC32C of the
// length bytes][data][uint32 masked CRC32C of data], all little-endian. Both
// checksums are verified, so a corrupt or truncated file is a Status.
#pragma once

#include <cstdint>
#include <fstream>
#include <memory>
#include <string>

#include "common/status.h"

namespace fleetcal::data {

// CRC-32C (Castagnoli), as TensorFlow's crc32c::Value.
uint32_t Crc32c(const void* data, size_t size);
// TFRecord's masked CRC: rotate right by 15 and add 0xa282ead8.
uint32_t MaskCrc(uint32_t crc);

class TFRecordReader {
 public:
  static StatusOr<std::unique_ptr<TFRecordReader>> Open(const std::string& path);
  // Reads the next record into `record`; false at a clean end of file.
  StatusOr<bool> Next(std::string* record);
  int64_t records_read() const { return count_; }

 private:
  explicit TFRecordReader(const std::string& path) : path_(path), in_(path, std::ios::binary) {}
  std::string path_;
  std::ifstream in_;
  int64_t count_ = 0;
  uint64_t offset_ = 0;
};

// One record in TFRecord framing (for writers and tests).
std::string EncodeTFRecord(const std::string& data);

}  // namespace fleetcal::data
