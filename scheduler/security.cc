#include "scheduler/security.h"

#include <chrono>

#include <spdlog/spdlog.h>

namespace fleetcal::scheduler {

namespace {

constexpr const char* kZapEndpoint = "inproc://zeromq.zap.01";

// RFC 27 request frames.
enum ZapFrame { kVersion, kRequestId, kDomain, kAddress, kIdentity, kMechanism, kCredentials };

}  // namespace

std::string ZapVerdict(const std::vector<std::string>& request,
                       const std::set<std::string>& allowed) {
  if (request.size() < kCredentials || request[kVersion] != "1.0") return "500";
  if (request[kDomain] != curve::kZapDomain) return "400";
  // A ROUTER that is a CURVE server never meets NULL or PLAIN peers (their
  // greeting does not match), but the check costs nothing.
  if (request[kMechanism] != "CURVE" || request.size() != kCredentials + 1) return "400";
  const std::string& key = request[kCredentials];
  if (key.size() != 32) return "400";
  char z85[curve::kZ85KeyChars + 1] = {0};
  if (!zmq_z85_encode(z85, reinterpret_cast<const uint8_t*>(key.data()), key.size())) return "400";
  return allowed.count(z85) ? "200" : "400";
}

std::string ZapUserId(const std::vector<std::string>& request,
                      const std::map<std::string, std::string>& bound) {
  if (request.size() != kCredentials + 1 || request[kCredentials].size() != 32) return "";
  char z85[curve::kZ85KeyChars + 1] = {0};
  const std::string& key = request[kCredentials];
  if (!zmq_z85_encode(z85, reinterpret_cast<const uint8_t*>(key.data()), key.size())) return "";
  auto it = bound.find(z85);
  return it == bound.end() ? "" : it->second;
}

CurveServer::CurveServer(zmq::context_t& context, curve::ServerKeys keys)
    : keys_(std::move(keys)), handler_(context, zmq::socket_type::rep) {}

StatusOr<std::unique_ptr<CurveServer>> CurveServer::Start(zmq::context_t& context,
                                                          curve::ServerKeys keys) {
  if (!keys.enabled()) return InvalidArgument("scheduler: CURVE without a secret key");
  if (keys.allowed.empty()) return InvalidArgument("scheduler: CURVE with an empty allowlist");
  std::unique_ptr<CurveServer> s(new CurveServer(context, std::move(keys)));
  try {
    s->handler_.set(zmq::sockopt::linger, 0);
    // Bound here, on the caller's thread, so that the handler exists before
    // Start returns and so before any ROUTER of this context binds.
    s->handler_.bind(kZapEndpoint);
  } catch (const zmq::error_t& e) {
    return Unavailable(std::string("scheduler: cannot bind the ZAP handler on ") + kZapEndpoint +
                       ": " + e.what());
  }
  // The socket moves to the handler thread; thread creation is the full
  // memory barrier ZeroMQ asks for when a socket changes threads.
  s->thread_ = std::thread([p = s.get()] { p->Serve(); });
  spdlog::info("scheduler: CURVE on, public key {}, {} allowed keys", s->public_key(),
               s->keys_.allowed.size());
  return s;
}

CurveServer::~CurveServer() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
}

Status CurveServer::Secure(zmq::socket_t& router) {
  RETURN_IF_ERROR(curve::ApplyServerKeys(router, keys_.own, &enforced_));
  if (!enforced_) {
    // Fail closed: without the option libzmq admits a CURVE peer whenever no
    // ZAP handler answers, so this build cannot promise what --keys means.
    return FailedPrecondition("scheduler: this libzmq cannot set ZMQ_ZAP_ENFORCE_DOMAIN (built "
                              "without its draft API); refusing to serve CURVE without it");
  }
  return Status::Ok();
}

void CurveServer::Serve() {
  while (!stop_.load()) {
    zmq::pollitem_t item{static_cast<void*>(handler_), 0, ZMQ_POLLIN, 0};
    std::vector<std::string> request;
    try {
      if (zmq::poll(&item, 1, std::chrono::milliseconds(100)) <= 0) continue;
      zmq::message_t frame;
      do {
        if (!handler_.recv(frame, zmq::recv_flags::dontwait)) break;
        request.push_back(frame.to_string());
      } while (frame.more());
    } catch (const zmq::error_t& e) {
      if (e.num() == EINTR) continue;
      // The socket stays bound (closed by the destructor): handshakes then
      // wait for an answer that never comes, which refuses them. Closing it
      // would let libzmq admit peers without asking.
      spdlog::error("scheduler: ZAP handler stops; no new peer is admitted: {}", e.what());
      break;
    }
    if (request.empty()) continue;
    Answer(request);
  }
}

void CurveServer::Answer(const std::vector<std::string>& request) {
  const std::string code = ZapVerdict(request, keys_.allowed);
  const std::string id = request.size() > kRequestId ? request[kRequestId] : "";
  if (code == "200") {
    ++admitted_;
  } else {
    ++refused_;
    // A refused DEALER reconnects every 100 ms: one line per address a minute.
    const std::string address = request.size() > kAddress ? request[kAddress] : "?";
    const auto now = std::chrono::steady_clock::now();
    if (last_warned_.size() > 1024) last_warned_.clear();
    auto it = last_warned_.find(address);
    if (it == last_warned_.end() || now - it->second > std::chrono::minutes(1)) {
      last_warned_[address] = now;
      spdlog::warn("scheduler: refused a {} peer from {} ({}; {} refusals so far)",
                   request.size() > kMechanism ? request[kMechanism] : "?", address,
                   code == "400" ? "key not in the allowlist" : "malformed ZAP request",
                   refused_.load());
    }
  }
  // The reply must go out even for a malformed request: a REP that skips
  // one answers nothing after it, and every later handshake would hang.
  // The user id of an admitted key bound to a worker id (allowlist
  // "worker=ID"): libzmq puts it on every message of that peer ("User-Id"),
  // and the scheduler lets the peer act as that worker only.
  const std::string user = code == "200" ? ZapUserId(request, keys_.bound) : "";
  const std::vector<std::string> reply = {"1.0", id, code, code == "200" ? "OK" : "refused",
                                          user, ""};
  try {
    for (size_t i = 0; i < reply.size(); ++i) {
      handler_.send(zmq::buffer(reply[i]),
                    i + 1 < reply.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
    }
  } catch (const zmq::error_t& e) {
    spdlog::error("scheduler: ZAP reply: {}", e.what());
  }
}

}  // namespace fleetcal::scheduler
