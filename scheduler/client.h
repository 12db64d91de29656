// The client side of the protocol for the CLI: one DEALER, one request at a
// time, a reply of the same type or ERROR turned into a Status.
#pragma once

#include <memory>
#include <string>

#include "common/protocol.h"
#include "common/status.h"

namespace zmq {
class context_t;
}

namespace fleetcal::scheduler {

// `flag` when not empty, else $FLEETCAL_SCHEDULER, else tcp://127.0.0.1:5555.
std::string SchedulerEndpoint(const std::string& flag);

class Client {
 public:
  static StatusOr<std::unique_ptr<Client>> Connect(const std::string& endpoint,
                                                   int timeout_ms = 10'000);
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
  std::unique_ptr<zmq::context_t> context_;
  std::unique_ptr<Sock> sock_;
};

}  // namespace fleetcal::scheduler
