// Fuzzes the safetensors reader: any bytes give a Status or a valid file whose
// every tensor can be read without touching memory outside the buffer.
#include <cstdint>
#include <string>

#include "common/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  auto f = fleetcal::SafetensorsFile::FromBytes(std::string(reinterpret_cast<const char*>(data), size));
  if (!f.ok()) return 0;
  volatile uint8_t sink = 0;
  for (const auto& name : (*f)->names()) {
    auto t = (*f)->Get(name);
    if (!t.ok()) __builtin_trap();
    for (size_t i = 0; i < t->bytes; ++i) sink ^= t->data[i];
    auto v = (*f)->ReadF32(name);
    (void)v;
  }
  return 0;
}
