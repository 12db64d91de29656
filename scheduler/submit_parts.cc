#include "scheduler/submit_parts.h"

namespace fleetcal::scheduler {

using nlohmann::json;

namespace {

// What a part's segments cost while held: their text plus the JSON nodes
// around them, near enough to bound the total.
int64_t SegmentBytes(const json& segments) {
  int64_t n = 0;
  for (const auto& s : segments) {
    n += 96 + static_cast<int64_t>(s["scene"].get_ref<const std::string&>().size() +
                                   s["path"].get_ref<const std::string&>().size());
  }
  return n;
}

std::string PartName(int64_t part, int64_t parts) {
  return "submit part " + std::to_string(part) + " of " + std::to_string(parts);
}

}  // namespace

void SubmitParts::DropIdle(int64_t now_ms) {
  for (auto it = uploads_.begin(); it != uploads_.end();) {
    if (now_ms - it->second.last_ms > limits_.idle_ms) {
      bytes_ -= it->second.bytes;
      it = uploads_.erase(it);
    } else {
      ++it;
    }
  }
}

void SubmitParts::Drop(const std::string& run_id) {
  auto it = uploads_.find(run_id);
  if (it == uploads_.end()) return;
  bytes_ -= it->second.bytes;
  uploads_.erase(it);
}

StatusOr<SubmitPartOutcome> SubmitParts::Add(const std::string& run_id, json part, int64_t now_ms) {
  DropIdle(now_ms);
  const int64_t index = part.value("part", int64_t{0});
  const int64_t parts = part.value("parts", int64_t{1});
  if (index == 0) {
    Drop(run_id);
    if (static_cast<int>(uploads_.size()) >= limits_.max_uploads) {
      return FailedPrecondition("submit: " + std::to_string(uploads_.size()) +
                                " uploads of large runs are in progress; try again later");
    }
    Upload& u = uploads_[run_id];
    u.parts = parts;
    u.body = part;  // the request's fields; its segments are appended below
    u.body["segments"] = json::array();
    for (const char* k : {"part", "parts", "first"}) u.body.erase(k);
    return Append(run_id, u, std::move(part), now_ms);
  }
  auto it = uploads_.find(run_id);
  if (it == uploads_.end()) {
    return NotFound(PartName(index, parts) + " of run " + run_id +
                    " arrived without the parts before it (the scheduler restarted, or the upload "
                    "was idle too long); send the request again from part 0");
  }
  return Append(run_id, it->second, std::move(part), now_ms);
}

StatusOr<SubmitPartOutcome> SubmitParts::Append(const std::string& run_id, Upload& u, json part,
                                                int64_t now_ms) {
  const int64_t index = part.value("part", int64_t{0});
  const int64_t parts = part.value("parts", int64_t{1});
  const int64_t held = static_cast<int64_t>(u.body["segments"].size());
  if (index < u.next_part) return SubmitPartOutcome{false, json(), held};  // a resend
  Status refused;
  if (parts != u.parts) {
    refused = InvalidArgument(PartName(index, parts) + ": part 0 announced " +
                              std::to_string(u.parts) + " parts");
  } else if (index != u.next_part) {
    refused = InvalidArgument(PartName(index, parts) + ": part " + std::to_string(u.next_part) +
                              " comes first");
  } else if (part.value("first", int64_t{0}) != held) {
    refused = InvalidArgument(PartName(index, parts) + ": its segments start at segments[" +
                              std::to_string(part.value("first", int64_t{0})) + "], but " +
                              std::to_string(held) + " arrived before it");
  }
  const int64_t bytes = refused.ok() ? SegmentBytes(part["segments"]) : 0;
  if (refused.ok() && bytes_ + bytes > limits_.max_bytes) {
    refused = FailedPrecondition("submit: uploads of large runs hold over " +
                                 std::to_string(limits_.max_bytes >> 20) +
                                 " MiB of segments; try again later");
  }
  if (!refused.ok()) {
    Drop(run_id);
    return refused;
  }
  json& segments = u.body["segments"];
  for (auto& s : part["segments"]) segments.push_back(std::move(s));
  u.bytes += bytes;
  bytes_ += bytes;
  u.last_ms = now_ms;
  u.next_part = index + 1;
  SubmitPartOutcome out;
  out.received = static_cast<int64_t>(segments.size());
  if (u.next_part < u.parts) return out;
  out.complete = true;
  out.body = std::move(u.body);
  Drop(run_id);
  return out;
}

}  // namespace fleetcal::scheduler
