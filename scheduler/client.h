// The client side of the protocol for the CLI: one DEALER, one request at a
// time, a reply of the same type or ERROR turned into a Status.
#pragma once

#include <memory>
#include <string>

#include "common/curve.h"
#include "common/protocol.h"
#include "common/status.h"

namespace zmq {
class context_t;
}

namespace fleetcal::scheduler {

// `flag` when not empty, else $FLEETCAL_SCHEDULER, else tcp://127.0.0.1:5555.
std::string SchedulerEndpoint(const std::string& flag);

// The key files a client uses when Connect is given no keys: what the CLI's
// --keys/--server-key/--secret-key set here (one command per process), else
// $FLEETCAL_KEYS_DIR (scheduler.key and client.key_secret). Neither: no CURVE.
curve::KeyFiles& ClientKeyFlags();
StatusOr<curve::ClientKeys> DefaultClientKeys();

class Client {
 public:
  // `keys` null: DefaultClientKeys(). Unreadable or malformed key files are
  // InvalidArgument naming the file.
  static StatusOr<std::unique_ptr<Client>> Connect(const std::string& endpoint,
                                                   int timeout_ms = 10'000,
                                                   const curve::ClientKeys* keys = nullptr);
  ~Client();
  // Sends `request` and waits for its reply. ERROR replies become a Status:
  // not_found -> NotFound, bad_request -> InvalidArgument, others -> FailedPrecondition.
  // No reply within the timeout -> Unavailable.
  StatusOr<protocol::Message> Request(const protocol::Message& request);
  const std::string& endpoint() const { return endpoint_; }

 private:
  Client() = default;
  struct Sock;
  std::string endpoint_;
  int timeout_ms_ = 10'000;
  bool curve_ = false;
  std::unique_ptr<zmq::context_t> context_;
  std::unique_ptr<Sock> sock_;
};

}  // namespace fleetcal::scheduler
