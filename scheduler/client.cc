#include "scheduler/client.h"

#include <chrono>
#include <thread>
#include <cstdlib>

#include <zmq.hpp>

#include "common/error_message.h"

namespace fleetcal::scheduler {

struct Client::Sock {
  explicit Sock(zmq::context_t& c) : s(c, zmq::socket_type::dealer) {}
  zmq::socket_t s;
};

std::string SchedulerEndpoint(const std::string& flag) {
  if (!flag.empty()) return flag;
  const char* env = std::getenv("FLEETCAL_SCHEDULER");
  if (env && *env) return env;
  return "tcp://127.0.0.1:5555";
}

curve::KeyFiles& ClientKeyFlags() {
  static curve::KeyFiles flags;
  return flags;
}

StatusOr<curve::ClientKeys> DefaultClientKeys() {
  curve::KeyFiles files = ClientKeyFlags();
  if (files.dir.empty() && files.server_key.empty() && files.secret_key.empty()) {
    files.dir = curve::KeysDirFromEnvironment();
  }
  return curve::LoadClientKeys(files, "client");
}

Client::~Client() = default;

StatusOr<std::unique_ptr<Client>> Client::Connect(const std::string& endpoint, int timeout_ms,
                                                  const curve::ClientKeys* keys) {
  curve::ClientKeys defaults;
  if (!keys) {
    ASSIGN_OR_RETURN(defaults, DefaultClientKeys());
    keys = &defaults;
  }
  std::unique_ptr<Client> c(new Client());
  c->endpoint_ = endpoint;
  c->timeout_ms_ = timeout_ms;
  c->curve_ = keys->enabled();
  try {
    c->context_ = std::make_unique<zmq::context_t>(1);
    c->sock_ = std::make_unique<Sock>(*c->context_);
    c->sock_->s.set(zmq::sockopt::linger, 0);
    c->sock_->s.set(zmq::sockopt::maxmsgsize, protocol::kMaxSocketMessageBytes);
    // Explicit marks: a client has one request in flight; a scheduler that
    // answers a burst (late replies) is held to this many messages.
    c->sock_->s.set(zmq::sockopt::sndhwm, 100);
    c->sock_->s.set(zmq::sockopt::rcvhwm, 100);
    RETURN_IF_ERROR(curve::ApplyClientKeys(c->sock_->s, *keys));
    c->sock_->s.connect(endpoint);
  } catch (const zmq::error_t& e) {
    return InvalidArgument("cannot connect to scheduler endpoint '" + endpoint + "': " + e.what());
  }
  return c;
}

StatusOr<protocol::Message> Client::Request(const protocol::Message& request) {
  zmq::socket_t& s = sock_->s;
  // Blocking send: the DEALER queues it until the connection is up.
  std::vector<std::string> frames = protocol::Encode(request, false);
  auto send = [&]() -> Status {
    try {
      for (size_t i = 0; i < frames.size(); ++i) {
        s.send(zmq::buffer(frames[i]),
               i + 1 < frames.size() ? zmq::send_flags::sndmore : zmq::send_flags::none);
      }
    } catch (const zmq::error_t& e) {
      return Unavailable(std::string("send to scheduler: ") + e.what());
    }
    return Status::Ok();
  };
  RETURN_IF_ERROR(send());
  // A "rate_limited" answer (this client asked for too much too fast) is
  // waited out and the request sent again, until the timeout.
  int64_t backoff_ms = 20;
  auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms_);
  while (true) {
    auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) {
      // A CURVE scheduler that refuses our keys looks exactly like silence.
      return Unavailable("no answer from the scheduler at " + endpoint_ +
                         (curve_ ? " (is it running? set --connect or FLEETCAL_SCHEDULER; is "
                                   "this client's public key in its allowlist and the server "
                                   "key its own?)"
                                 : " (is it running? set --connect or FLEETCAL_SCHEDULER; a "
                                   "scheduler with CURVE needs --keys or FLEETCAL_KEYS_DIR)"));
    }
    zmq::pollitem_t item{static_cast<void*>(s), 0, ZMQ_POLLIN, 0};
    try {
      zmq::poll(&item, 1, left);
    } catch (const zmq::error_t& e) {
      if (e.num() == EINTR) continue;
      return Unavailable(std::string("poll: ") + e.what());
    }
    if (!(item.revents & ZMQ_POLLIN)) continue;
    auto m = protocol::RecvMessage(s, false, protocol::Direction::kFromScheduler);
    if (!m.ok()) {
      if (m.status().code() == StatusCode::kNotFound) continue;
      return m.status();
    }
    if (m->type == protocol::Type::kError) {
      ASSIGN_OR_RETURN(protocol::ErrorMessage error, protocol::ErrorMessage::Decode(*m));
      const std::string& code = error.code;
      const std::string& msg = error.message;
      if (code == "rate_limited" && std::chrono::steady_clock::now() +
                                            std::chrono::milliseconds(backoff_ms) < deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(backoff_ms));
        backoff_ms = std::min<int64_t>(backoff_ms * 2, 1000);
        RETURN_IF_ERROR(send());
        continue;
      }
      if (code == "not_found") return NotFound(msg);
      if (code == "bad_request") return InvalidArgument(msg);
      return FailedPrecondition(msg);
    }
    if (m->type != request.type) continue;  // a late reply to an earlier request
    return m;
  }
}

}  // namespace fleetcal::scheduler
