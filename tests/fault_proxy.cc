#include "tests/fault_proxy.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>

namespace fleetcal::testing {

namespace {

// A direction stops reading once this much waits in its queue, so that a
// partition or a bandwidth cap pushes back on the sender as a slow link does.
constexpr size_t kMaxQueuedBytes = 1 << 20;
constexpr size_t kReadChunk = 16 << 10;

int64_t NowUs() {
  return std::chrono::duration_cast<std::chrono::microseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

void SetNonBlocking(int fd) { ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) | O_NONBLOCK); }

}  // namespace

FaultProxy::FaultProxy(int upstream_port, uint64_t seed) : upstream_port_(upstream_port), rng_(seed) {
  listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
  if (listen_fd_ < 0) return;
  int one = 1;
  ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || ::listen(listen_fd_, 64) != 0 ||
      ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&addr), &len) != 0 || ::pipe(wake_) != 0) {
    ::close(listen_fd_);
    listen_fd_ = -1;
    return;
  }
  port_ = ntohs(addr.sin_port);
  SetNonBlocking(listen_fd_);
  SetNonBlocking(wake_[0]);
  thread_ = std::thread([this] { Loop(); });
}

FaultProxy::~FaultProxy() {
  stop_ = true;
  if (wake_[1] >= 0) (void)!::write(wake_[1], "x", 1);
  if (thread_.joinable()) thread_.join();
  for (auto& c : connections_) Close(*c, /*reset=*/false);
  for (int fd : {listen_fd_, wake_[0], wake_[1]})
    if (fd >= 0) ::close(fd);
}

void FaultProxy::SetLink(const LinkFaults& faults) {
  std::lock_guard<std::mutex> lock(mu_);
  faults_ = faults;
}

void FaultProxy::Partition(bool partitioned) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    partitioned_ = partitioned;
  }
  (void)!::write(wake_[1], "x", 1);
}

void FaultProxy::ResetAll() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    reset_requested_ = true;
  }
  (void)!::write(wake_[1], "x", 1);
  // Returns once the loop has done it, so the test's next step sees it done.
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!reset_requested_) return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

int FaultProxy::open_connections() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(connections_.size());
}

void FaultProxy::Accept() {
  for (;;) {
    int client = ::accept(listen_fd_, nullptr, nullptr);
    if (client < 0) return;
    int upstream = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = htons(static_cast<uint16_t>(upstream_port_));
    if (upstream < 0 || ::connect(upstream, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
      // Nothing listens upstream (the scheduler is down): refuse as it would.
      if (upstream >= 0) ::close(upstream);
      linger lg{1, 0};
      ::setsockopt(client, SOL_SOCKET, SO_LINGER, &lg, sizeof(lg));
      ::close(client);
      continue;
    }
    int one = 1;
    for (int fd : {client, upstream}) {
      SetNonBlocking(fd);
      ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
    }
    auto c = std::make_unique<Connection>();
    c->up.from = client;
    c->up.to = upstream;
    c->down.from = upstream;
    c->down.to = client;
    ++accepted_;
    std::lock_guard<std::mutex> lock(mu_);
    connections_.push_back(std::move(c));
  }
}

void FaultProxy::ReadInto(Direction& d, int64_t now_us) {
  char buf[kReadChunk];
  const ssize_t n = ::recv(d.from, buf, sizeof(buf), 0);
  if (n == 0) {
    d.from_closed = true;
    return;
  }
  if (n < 0) {
    // A reset from one end resets the other: the proxy is not there to hide it.
    if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) d.from_closed = d.from_reset = true;
    return;
  }
  LinkFaults f;
  {
    std::lock_guard<std::mutex> lock(mu_);
    f = faults_;
  }
  int64_t release = now_us + int64_t{f.latency_ms} * 1000;
  if (f.jitter_ms > 0) release += static_cast<int64_t>(rng_() % (uint64_t(f.jitter_ms) * 1000));
  if (f.bytes_per_second > 0)
    release = std::max(release, d.last_release_us + static_cast<int64_t>(1e6 * n / f.bytes_per_second));
  release = std::max(release, d.last_release_us);
  d.last_release_us = release;
  d.queue.push_back(Chunk{release, std::string(buf, static_cast<size_t>(n)), 0});
}

void FaultProxy::WriteFrom(Direction& d, int64_t now_us, Connection& c) {
  while (!d.queue.empty() && d.queue.front().release_us <= now_us) {
    Chunk& ch = d.queue.front();
    const ssize_t n = ::send(d.to, ch.bytes.data() + ch.sent, ch.bytes.size() - ch.sent, MSG_NOSIGNAL);
    if (n < 0) {
      if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) c.dead = true;
      return;
    }
    ch.sent += static_cast<size_t>(n);
    forwarded_ += n;
    if (ch.sent < ch.bytes.size()) return;
    d.queue.pop_front();
  }
}

void FaultProxy::Close(Connection& c, bool reset) {
  for (int* fd : {&c.up.from, &c.up.to}) {
    if (*fd < 0) continue;
    if (reset) {
      linger lg{1, 0};
      ::setsockopt(*fd, SOL_SOCKET, SO_LINGER, &lg, sizeof(lg));
    }
    ::close(*fd);
    *fd = -1;
  }
  c.down.from = c.down.to = -1;
  c.dead = true;
}

void FaultProxy::Loop() {
  while (!stop_) {
    bool partitioned, reset;
    {
      std::lock_guard<std::mutex> lock(mu_);
      partitioned = partitioned_;
      reset = reset_requested_;
    }
    if (reset) {
      for (auto& c : connections_) Close(*c, /*reset=*/true);
      std::lock_guard<std::mutex> lock(mu_);
      connections_.clear();
      reset_requested_ = false;
    }
    // One pollfd per socket and interest; index -> (connection, direction).
    std::vector<pollfd> fds = {{listen_fd_, POLLIN, 0}, {wake_[0], POLLIN, 0}};
    int64_t now = NowUs(), next_release = now + 50'000;
    if (!partitioned) {
      for (auto& c : connections_)
        for (Direction* d : {&c->up, &c->down}) {
          size_t queued = 0;
          for (const auto& ch : d->queue) queued += ch.bytes.size() - ch.sent;
          if (!d->from_closed && queued < kMaxQueuedBytes) fds.push_back({d->from, POLLIN, 0});
          if (!d->queue.empty()) {
            if (d->queue.front().release_us <= now) fds.push_back({d->to, POLLOUT, 0});
            else next_release = std::min(next_release, d->queue.front().release_us);
          }
        }
    }
    const int timeout_ms = static_cast<int>(std::max<int64_t>(0, (next_release - now + 999) / 1000));
    if (::poll(fds.data(), fds.size(), timeout_ms) < 0 && errno != EINTR) return;
    if (fds[1].revents & POLLIN) {
      char drain[64];
      while (::read(wake_[0], drain, sizeof(drain)) > 0) {
      }
    }
    if (fds[0].revents & POLLIN) Accept();
    if (partitioned) continue;
    now = NowUs();
    for (auto& c : connections_) {
      for (Direction* d : {&c->up, &c->down}) {
        for (const pollfd& p : fds)
          if (p.fd == d->from && (p.events & POLLIN) && (p.revents & (POLLIN | POLLHUP | POLLERR))) ReadInto(*d, now);
        WriteFrom(*d, now, *c);
        // EOF from one side, everything forwarded: pass the EOF on.
        if (d->from_closed && d->queue.empty() && d->to >= 0) ::shutdown(d->to, SHUT_WR);
      }
      if (c->up.from_closed && c->down.from_closed && c->up.queue.empty() && c->down.queue.empty()) c->dead = true;
      const bool reset_by_peer = c->up.from_reset || c->down.from_reset;
      if (c->dead || reset_by_peer) Close(*c, reset_by_peer);
    }
    std::lock_guard<std::mutex> lock(mu_);
    connections_.erase(std::remove_if(connections_.begin(), connections_.end(),
                                      [](const std::unique_ptr<Connection>& c) { return c->dead; }),
                       connections_.end());
  }
}

}  // namespace fleetcal::testing
