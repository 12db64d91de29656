// Header-only checks of PNG and JPEG files: size and completeness without a
// pixel decode. cv::imread is not enough here: a truncated JPEG decodes with a
// warning into a grey-padded image, which would silently poison a calibration.
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "jobs/data/segment.h"

namespace fleetcal::data {
namespace {

uint32_t Be32(const unsigned char* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | p[3];
}
uint16_t Be16(const unsigned char* p) { return uint16_t((p[0] << 8) | p[1]); }

StatusOr<ImageHeader> PngHeader(const std::string& path, const std::string& bytes) {
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  if (bytes.size() < 8 + 25 + 12) return DataLoss(path + ": truncated PNG (" + std::to_string(bytes.size()) + " bytes)");
  if (std::memcmp(b + 12, "IHDR", 4) != 0) return DataLoss(path + ": PNG without IHDR chunk");
  ImageHeader h;
  h.width = int(Be32(b + 16));
  h.height = int(Be32(b + 20));
  h.bit_depth = b[24];
  switch (b[25]) {  // colour type
    case 0: h.channels = 1; break;
    case 2: h.channels = 3; break;
    case 3: h.channels = 3; break;  // palette, decoded as RGB
    case 4: h.channels = 2; break;
    case 6: h.channels = 4; break;
    default: return DataLoss(path + ": PNG with unknown colour type " + std::to_string(b[25]));
  }
  // A complete PNG ends with the IEND chunk: length 0, "IEND", CRC AE 42 60 82.
  const unsigned char* tail = b + bytes.size() - 12;
  if (Be32(tail) != 0 || std::memcmp(tail + 4, "IEND", 4) != 0) {
    return DataLoss(path + ": truncated PNG (no IEND chunk at the end); re-export the frame");
  }
  if (h.width <= 0 || h.height <= 0) return DataLoss(path + ": PNG with zero size");
  return h;
}

StatusOr<ImageHeader> JpegHeader(const std::string& path, const std::string& bytes) {
  const auto* b = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  // Complete JPEGs end with EOI (FF D9); some writers pad a few bytes after it.
  bool eoi = false;
  const size_t lo = n > 64 ? n - 64 : 0;
  for (size_t k = n - 1; k > lo && !eoi; --k) eoi = b[k - 1] == 0xFF && b[k] == 0xD9;
  if (!eoi) return DataLoss(path + ": truncated JPEG (no end-of-image marker); re-export the frame");
  size_t p = 2;
  while (p + 4 <= n) {
    if (b[p] != 0xFF) return DataLoss(path + ": corrupt JPEG marker at byte " + std::to_string(p));
    unsigned char marker = b[p + 1];
    if (marker == 0xFF) { ++p; continue; }
    if (marker == 0xD8 || (marker >= 0xD0 && marker <= 0xD7) || marker == 0x01) { p += 2; continue; }
    uint16_t len = Be16(b + p + 2);
    bool sof = (marker >= 0xC0 && marker <= 0xCF) && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
    if (sof) {
      if (p + 10 > n) break;
      ImageHeader h;
      h.bit_depth = b[p + 4];
      h.height = Be16(b + p + 5);
      h.width = Be16(b + p + 7);
      h.channels = b[p + 9];
      if (h.width <= 0 || h.height <= 0) return DataLoss(path + ": JPEG with zero size");
      return h;
    }
    if (marker == 0xDA) break;  // start of scan before any frame header
    p += 2 + len;
  }
  return DataLoss(path + ": JPEG without a frame header (SOF)");
}

}  // namespace

StatusOr<ImageHeader> ReadImageHeader(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFound(path + ": cannot open image");
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) return IoError(path + ": read failed");
  static const unsigned char kPng[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  if (bytes.size() >= 8 && std::memcmp(bytes.data(), kPng, 8) == 0) return PngHeader(path, bytes);
  if (bytes.size() >= 3 && uint8_t(bytes[0]) == 0xFF && uint8_t(bytes[1]) == 0xD8) {
    return JpegHeader(path, bytes);
  }
  if (bytes.empty()) return DataLoss(path + ": empty image file");
  return InvalidArgument(path + ": not a PNG or JPEG file");
}

}  // namespace fleetcal::data
