// Fuzzes the segment list parser: any text gives entries with a non-empty scene
// and path on a valid line number, or an error.
#include <cstdint>
#include <string>

#include "common/segment_list.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size);
  auto list = fleetcal::ParseSegmentList(text, "base");
  if (!list.ok()) return 0;
  for (const auto& e : *list) {
    if (e.scene.empty() || e.path.empty() || e.line < 1) __builtin_trap();
  }
  return 0;
}
