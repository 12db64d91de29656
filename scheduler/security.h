// CURVE on the scheduler's ROUTER, failing closed. libzmq admits any CURVE
// peer that completes the handshake when no ZAP handler (RFC 27) answers, so
// the handler here is bound on inproc://zeromq.zap.01 of the ROUTER's context
// before the ROUTER binds, is destroyed only after it, and admits only the
// allowlisted public keys with mechanism CURVE in the fleetcal domain.
// ZMQ_ZAP_ENFORCE_DOMAIN is set too where libzmq has it.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <zmq.hpp>

#include "common/curve.h"
#include "common/status.h"

namespace fleetcal::scheduler {

class CurveServer {
 public:
  // Binds the ZAP handler in `context` and starts its thread. `context` must
  // outlive the CurveServer.
  static StatusOr<std::unique_ptr<CurveServer>> Start(zmq::context_t& context,
                                                      curve::ServerKeys keys);
  ~CurveServer();  // stops and joins the handler
  CurveServer(const CurveServer&) = delete;
  CurveServer& operator=(const CurveServer&) = delete;

  // Makes `router` a CURVE server of this key pair in the ZAP domain; call
  // before it binds. Destroy `router` before this object.
  Status Secure(zmq::socket_t& router);

  const std::string& public_key() const { return keys_.own.public_key; }
  bool domain_enforced() const { return enforced_; }
  int64_t admitted() const { return admitted_.load(); }
  int64_t refused() const { return refused_.load(); }

 private:
  CurveServer(zmq::context_t& context, curve::ServerKeys keys);
  void Serve();
  // One ZAP reply: the frames of RFC 27 for `request`.
  void Answer(const std::vector<std::string>& request);

  curve::ServerKeys keys_;
  zmq::socket_t handler_;  // REP on inproc://zeromq.zap.01; the handler thread's once started
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> admitted_{0};
  std::atomic<int64_t> refused_{0};
  bool enforced_ = false;
  // Handler thread only: when each address was last logged as refused.
  std::map<std::string, std::chrono::steady_clock::time_point> last_warned_;
  std::thread thread_;
};

// The reply of the handler to one ZAP request (exposed for tests):
// "200" for version 1.0, domain fleetcal, mechanism CURVE and a 32-byte key in
// `allowed` (Z85); "400" otherwise; "500" for a request that is not RFC 27.
std::string ZapVerdict(const std::vector<std::string>& request,
                       const std::set<std::string>& allowed);
// The ZAP user id for `request`'s key: the worker id it is bound to, or "".
std::string ZapUserId(const std::vector<std::string>& request,
                      const std::map<std::string, std::string>& bound);

}  // namespace fleetcal::scheduler
