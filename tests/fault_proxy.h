// A fault-injecting TCP proxy for tests on loopback, the way Toxiproxy sits
// between a service and its clients: every connection accepted on its port is
// forwarded to `upstream`, each direction through a queue that adds latency
// with jitter and caps the bandwidth, and the test can reset every connection
// (RST, as a crashed middlebox does) or partition the link: bytes stop moving
// while both TCP connections stay open, the half-open case that TCP alone does
// not notice. This kernel has no netem, and nothing here leaves loopback.
//
//   FaultProxy proxy(upstream_port);
//   proxy.SetLink({.latency_ms = 50, .jitter_ms = 10, .bytes_per_second = 2e6});
//   worker connects to proxy.endpoint();
//   proxy.Partition(true);  ...  proxy.Partition(false);
//   proxy.ResetAll();
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <thread>
#include <vector>

namespace fleetcal::testing {

struct LinkFaults {
  int latency_ms = 0;            // added to every chunk, each way
  int jitter_ms = 0;             // plus uniform [0, jitter_ms); the byte order is kept
  double bytes_per_second = 0;   // each way, per connection; 0 = no cap
};

class FaultProxy {
 public:
  // Listens on a free loopback port and forwards to 127.0.0.1:upstream_port.
  explicit FaultProxy(int upstream_port, uint64_t seed = 1);
  ~FaultProxy();
  FaultProxy(const FaultProxy&) = delete;
  FaultProxy& operator=(const FaultProxy&) = delete;

  bool ok() const { return listen_fd_ >= 0; }
  int port() const { return port_; }
  std::string endpoint() const { return "tcp://127.0.0.1:" + std::to_string(port_); }

  // Applies to chunks read from now on.
  void SetLink(const LinkFaults& faults);
  // While partitioned, nothing is read or written on any connection (new ones
  // are accepted and held the same way); queued bytes wait. Healing resumes
  // every connection where it stopped.
  void Partition(bool partitioned);
  // Closes every open connection, both sides, with an RST.
  void ResetAll();

  int64_t connections_accepted() const { return accepted_.load(); }
  int64_t bytes_forwarded() const { return forwarded_.load(); }
  int open_connections() const;

 private:
  struct Chunk {
    int64_t release_us = 0;
    std::string bytes;
    size_t sent = 0;
  };
  struct Direction {
    int from = -1, to = -1;
    std::deque<Chunk> queue;
    int64_t last_release_us = 0;  // keeps the byte order under jitter
    bool from_closed = false;  // EOF or error read from `from`
    bool from_reset = false;   // the error was a reset
  };
  struct Connection {
    Direction up, down;  // client -> upstream, upstream -> client
    bool dead = false;
  };

  void Loop();
  void Accept();
  void ReadInto(Direction& d, int64_t now_us);
  void WriteFrom(Direction& d, int64_t now_us, Connection& c);
  void Close(Connection& c, bool reset);

  int upstream_port_;
  int listen_fd_ = -1;
  int port_ = 0;
  int wake_[2] = {-1, -1};  // a pipe that interrupts poll() on a control call
  mutable std::mutex mu_;
  LinkFaults faults_;
  bool partitioned_ = false;
  bool reset_requested_ = false;
  std::mt19937_64 rng_;
  std::vector<std::unique_ptr<Connection>> connections_;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> accepted_{0}, forwarded_{0};
  std::thread thread_;
};

}  // namespace fleetcal::testing
