// TFRecord container: records of [uint64 length][uint32 masked CRC32C of the
// length bytes][data][uint32 masked CRC32C of data], all little-endian. Both
// checksums are verified, so a corrupt or truncated file is a Status.
#pragma once

#include <cstdint>
#include <istream>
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
  // Reads records from memory; `name` stands for the path in messages.
  static std::unique_ptr<TFRecordReader> FromBytes(std::string bytes, const std::string& name);
  // Reads the next record into `record`; false at a clean end of file. A
  // length beyond the end of the input is DataLoss before anything is allocated.
  StatusOr<bool> Next(std::string* record);
  int64_t records_read() const { return count_; }

 private:
  TFRecordReader(std::string name, std::unique_ptr<std::istream> in, uint64_t size)
      : path_(std::move(name)), in_(std::move(in)), size_(size) {}
  std::string path_;
  std::unique_ptr<std::istream> in_;
  uint64_t size_ = 0;  // bytes in the input
  int64_t count_ = 0;
  uint64_t offset_ = 0;
};

// One record in TFRecord framing (for writers and tests).
std::string EncodeTFRecord(const std::string& data);

}  // namespace fleetcal::data
