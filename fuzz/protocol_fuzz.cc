// Fuzzes the wire codec: the input is split into frames at "\n--\n"; every frame
// sequence decodes to a valid message or an error, in both directions, with and
// without an identity frame, and a decoded message survives Encode -> Decode.
// The body of a type with a message struct is decoded with it too, as its
// receiver does (the codec leaves that body to the receiver).
#include <cstdint>
#include <string>
#include <vector>

#include "common/decode_with_its_struct.h"
#include "common/protocol.h"

namespace p = fleetcal::protocol;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::string in(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> frames;
  size_t start = 0;
  for (;;) {
    size_t at = in.find("\n--\n", start);
    if (at == std::string::npos) {
      frames.push_back(in.substr(start));
      break;
    }
    frames.push_back(in.substr(start, at - start));
    start = at + 4;
  }
  for (bool with_identity : {false, true}) {
    for (auto dir : {p::Direction::kToScheduler, p::Direction::kFromScheduler}) {
      auto m = p::Decode(frames, with_identity, dir);
      if (!m.ok()) continue;
      (void)p::DecodeWithItsStruct(*m, dir);
      auto again = p::Decode(p::Encode(*m, with_identity), with_identity, dir);
      if (!again.ok() || again->type != m->type || again->body != m->body ||
          again->frames != m->frames)
        __builtin_trap();
    }
  }
  return 0;
}
