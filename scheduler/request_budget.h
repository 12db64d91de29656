// Per-peer budget of client requests (STATUS, LOGS, PULL, SUBMIT, CANCEL,
// RETRY): a token bucket per ZeroMQ identity. A client that floods requests
// gets a cheap "rate_limited" error past its budget instead of a full reply,
// so it cannot take the loop's time from the workers (a slow client cannot
// stall dispatch). Workers' messages are never budgeted. The same
// bucket, counted in bytes, limits the artifact bytes a client is sent.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <unordered_map>

namespace fleetcal::scheduler {

class RequestBudget {
 public:
  // `per_s` requests a second on average, up to `burst` at once.
  RequestBudget(double per_s, double burst) : per_ms_(per_s / 1000.0), burst_(burst) {}

  // Whether `peer` may have one more request (or `cost` more units) answered
  // at `now_ms`; a cost above the burst is never granted.
  bool Take(const std::string& peer, int64_t now_ms, double cost = 1.0) {
    auto [it, fresh] = buckets_.try_emplace(peer, Bucket{burst_, now_ms});
    Bucket& b = it->second;
    if (!fresh) {
      b.tokens = std::min(burst_, b.tokens + per_ms_ * static_cast<double>(now_ms - b.last_ms));
      b.last_ms = now_ms;
    }
    if (b.tokens < cost) return false;
    b.tokens -= cost;
    return true;
  }
  // Drops the buckets of peers idle long enough to be full again: the map
  // holds only peers that asked recently.
  void ForgetIdle(int64_t now_ms) {
    const double refill_ms = burst_ / std::max(per_ms_, 1e-9);
    for (auto it = buckets_.begin(); it != buckets_.end();) {
      it = static_cast<double>(now_ms - it->second.last_ms) >= refill_ms ? buckets_.erase(it)
                                                                         : std::next(it);
    }
  }
  size_t peers() const { return buckets_.size(); }

 private:
  struct Bucket {
    double tokens;
    int64_t last_ms;
  };
  double per_ms_, burst_;
  std::unordered_map<std::string, Bucket> buckets_;
};

}  // namespace fleetcal::scheduler
