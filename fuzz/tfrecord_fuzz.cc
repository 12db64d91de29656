// Fuzzes the TFRecord reader and the Waymo Frame parse of its records: any
// bytes give records or a DataLoss, never a crash, a read outside the input
// or an allocation sized by a corrupt header, and a clean read returns exactly
// the records that were framed.
//
// The first byte picks the mode. Odd: the rest is the file as is. Even: the
// rest is cut into records ([1-byte length][bytes]...) that are framed with
// correct checksums, so the fuzzer gets past the CRCs to the record logic,
// then damaged as a corrupt file is: (first byte >> 1) % 4 = 0 untouched,
// 1 truncated, 2 one byte flipped, 3 a length field overwritten (with its
// checksum fixed up) at a fuzzer-chosen place.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "jobs/data/tfrecord.h"
#include "waymo_frame.pb.h"

namespace {

namespace d = fleetcal::data;

// Touches what the importer reads of a frame.
void ParseFrame(const std::string& record) {
  fleetcal::waymo::Frame frame;
  if (!frame.ParseFromString(record)) return;
  volatile size_t sink = frame.context().name().size();
  for (const auto& cal : frame.context().camera_calibrations()) {
    sink = sink + static_cast<size_t>(cal.intrinsic_size()) + static_cast<size_t>(cal.extrinsic().transform_size());
  }
  for (const auto& im : frame.images()) sink = sink + im.image().size();
  sink = sink + static_cast<size_t>(frame.pose().transform_size());
}

void PutLe(std::string* s, size_t at, uint64_t v, int bytes) {
  for (int i = 0; i < bytes && at + i < s->size(); ++i) (*s)[at + i] = static_cast<char>((v >> (8 * i)) & 0xFF);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 3) return 0;
  const uint8_t mode = data[0];
  // Where a damage lands (modes 1-3), from the next two bytes.
  const size_t where = static_cast<size_t>(data[1]) | static_cast<size_t>(data[2]) << 8;
  std::string rest(reinterpret_cast<const char*>(data) + 3, size - 3);
  std::string file;
  std::vector<std::string> framed;
  int damage = 0;
  if (mode & 1) {
    file = rest;
  } else {
    for (size_t i = 0; i < rest.size();) {
      size_t n = std::min<size_t>(static_cast<uint8_t>(rest[i]), rest.size() - i - 1);
      framed.push_back(rest.substr(i + 1, n));
      file += d::EncodeTFRecord(framed.back());
      i += 1 + n;
    }
    damage = (mode >> 1) % 4;
    if (damage == 1) {
      file.resize(file.empty() ? 0 : where % file.size());
    } else if (damage == 2 && !file.empty()) {
      file[where % file.size()] ^= static_cast<char>(1 + (mode >> 3));
    } else if (damage == 3 && !framed.empty()) {
      // Record k's length becomes a fuzzer-chosen value up to 2^40, with a
      // matching length CRC: only the bounds checks stand in the way.
      size_t k = where % framed.size(), at = 0;
      for (size_t i = 0; i < k; ++i) at += 16 + framed[i].size();
      uint64_t length = static_cast<uint64_t>(mode >> 3) << (where % 36);
      PutLe(&file, at, length, 8);
      PutLe(&file, at + 8, d::MaskCrc(d::Crc32c(file.data() + at, 8)), 4);
      if (length == framed[k].size()) damage = 0;
    }
  }
  auto reader = d::TFRecordReader::FromBytes(file, "fuzz.tfrecord");
  std::vector<std::string> records;
  std::string record;
  bool clean = false;
  for (;;) {
    auto more = reader->Next(&record);
    if (!more.ok()) {
      if (more.status().code() != fleetcal::StatusCode::kDataLoss) __builtin_trap();
      break;
    }
    if (!*more) {
      clean = true;
      break;
    }
    if (record.size() > file.size()) __builtin_trap();
    ParseFrame(record);
    records.push_back(record);
  }
  // Well-framed input reads back exactly.
  if (!(mode & 1) && damage == 0 && (!clean || records != framed)) __builtin_trap();
  return 0;
}
