// Time for the scheduler's state machine, the worker's timers and the store's
// timestamps, injectable so that tests drive lease expiry, backoff, heartbeats
// and the stall watchdog with a fake clock instead of sleeping.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>

namespace fleetcal {

class Clock {
 public:
  virtual ~Clock() = default;
  virtual int64_t NowMs() const = 0;
};

// Milliseconds since the Unix epoch: what the store keeps and the scheduler's
// leases are stamped with, so they survive a restart (a steady clock would not).
class SystemClock : public Clock {
 public:
  int64_t NowMs() const override {
    return std::chrono::duration_cast<std::chrono::milliseconds>(
               std::chrono::system_clock::now().time_since_epoch())
        .count();
  }
};

// Milliseconds of a monotonic clock: for intervals within one process (the
// worker's heartbeats and watchdog), which a wall-clock step must not stretch.
class SteadyClock : public Clock {
 public:
  int64_t NowMs() const override {
    return std::chrono::duration_cast<std::chrono::milliseconds>(
               std::chrono::steady_clock::now().time_since_epoch())
        .count();
  }
};

// Time that moves only when a test says so.
class FakeClock : public Clock {
 public:
  explicit FakeClock(int64_t start_ms = 1'700'000'000'000) : now_(start_ms) {}
  int64_t NowMs() const override { return now_.load(); }
  void Advance(int64_t ms) { now_ += ms; }
  void Set(int64_t ms) { now_ = ms; }

 private:
  std::atomic<int64_t> now_;
};

// Process-wide instances for the defaults of options that take a Clock*.
inline const Clock& DefaultSystemClock() {
  static const SystemClock clock;
  return clock;
}
inline const Clock& DefaultSteadyClock() {
  static const SteadyClock clock;
  return clock;
}

}  // namespace fleetcal
