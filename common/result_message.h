// RESULT (worker -> scheduler): the outcome of one attempt, with its metrics
// and artifacts (docs/PROTOCOL.md). The body's one typed form: the worker
// encodes it, the scheduler decodes it, which is its one check (the codec
// leaves the body to it), and reads the decoded fields.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol {

struct ResultMetric {
  std::string name;
  double value = 0;
  // Absent: the scheduler files it under the job's first scene.
  std::optional<std::string> scene;
  std::string variant;  // "" is sent as absent
};

struct ResultArtifact {
  std::string name;  // a plain file name
  std::string kind;
  std::string sha256;  // 64 lower-case hex digits
  int64_t bytes = 0;
  // Inline: its bytes are the message's next binary frame. Otherwise they
  // follow in CHUNKs under CREDIT.
  bool is_inline = true;
  std::vector<std::string> scenes;  // the scenes an adapter was trained on
};

struct ResultMessage {
  std::string job;
  int attempt = 0;
  bool ok = false;
  // A failure's Status text and whether another attempt could succeed; sent
  // only when !ok (absent error: the scheduler records "handler failed").
  std::optional<std::string> error;
  bool retryable = false;
  // Sent only when ok.
  std::vector<ResultMetric> metrics;
  std::vector<ResultArtifact> artifacts;

  // InvalidArgument naming the field when `m` is no well-formed RESULT,
  // including binary frames that are not one per inline artifact of its size.
  // The frames stay in `m`: frame i is the i-th inline artifact's bytes.
  static StatusOr<ResultMessage> Decode(const Message& m);
  // frames: one per inline artifact, in order.
  Message Encode(std::vector<std::string> frames = {}) const;
};

}  // namespace fleetcal::protocol
