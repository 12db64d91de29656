// The worker's transfers: fetching a job's inputs by artifact id, and
// uploading results with their artifacts (inline or in credit-paced chunks).
#include <fcntl.h>
#include <unistd.h>

#include "common/chunk_message.h"
#include "common/error_message.h"
#include "common/result_message.h"
#include "worker/worker_impl.h"

namespace fleetcal::worker {

namespace internal {

StatusOr<std::string> ReadRange(const std::string& path, int64_t offset, int64_t len) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return IoError("cannot open artifact " + path);
  std::string out(static_cast<size_t>(len), '\0');
  int64_t got = 0;
  while (got < len) {
    ssize_t n = ::pread(fd, out.data() + got, static_cast<size_t>(len - got), offset + got);
    if (n <= 0) break;
    got += n;
  }
  ::close(fd);
  if (got != len) return IoError("artifact " + path + " shrank while uploading");
  return out;
}

}  // namespace internal

Status Worker::Impl::FetchInputs(JobSpec& spec) {
  if (!spec.spec.contains("inputs") || !spec.spec["inputs"].is_object()) return Status::Ok();
  for (auto& [kind, input] : spec.spec["inputs"].items()) {
    if (!input.is_object() || !input.contains("artifact")) continue;
    auto path = Fetch(input);
    if (!path.ok()) return path.status().WithContext("job " + spec.job + " input " + kind);
    input["path"] = *path;
  }
  return Status::Ok();
}

StatusOr<std::string> Worker::Impl::Fetch(const json& input) {
  if (!input["artifact"].is_number_integer() || !input.value("sha256", json()).is_string() ||
      !input.value("name", json()).is_string()) {
    return InvalidArgument("malformed input description " + input.dump());
  }
  const std::string sha = input["sha256"].get<std::string>();
  const std::string cache_dir = options.scratch_root + "/cache";
  const std::string path = cache_dir + "/" + sha + "-" +
                           std::filesystem::path(input["name"].get<std::string>()).filename().string();
  if (FileExists(path)) return path;  // written only after its checksum matched
  RETURN_IF_ERROR(MakeDirs(cache_dir));
  std::string bytes;
  try {
    zmq::socket_t s(context, zmq::socket_type::dealer);
    s.set(zmq::sockopt::linger, 0);
    s.set(zmq::sockopt::maxmsgsize, protocol::kMaxSocketMessageBytes);
    RETURN_IF_ERROR(curve::ApplyClientKeys(s, options.curve_keys));
    s.connect(options.connect);
    // PULL replies past the scheduler's per-peer byte budget come back as
    // "rate_limited": wait and ask again (up to two minutes of waiting).
    int64_t backoff_ms = 20, waited_ms = 0;
    while (true) {
      Message req = protocol::Make(Type::kPull, {{"artifact", input["artifact"]},
                                                 {"offset", static_cast<int64_t>(bytes.size())}});
      RETURN_IF_ERROR(protocol::SendMessage(s, req, false));
      zmq::pollitem_t item{static_cast<void*>(s), 0, ZMQ_POLLIN, 0};
      if (zmq::poll(&item, 1, std::chrono::milliseconds(30'000)) <= 0) {
        return Unavailable("no answer from the scheduler while fetching artifact " +
                           input["artifact"].dump());
      }
      ASSIGN_OR_RETURN(Message reply,
                       protocol::RecvMessage(s, false, protocol::Direction::kFromScheduler));
      if (reply.type == Type::kError) {
        ASSIGN_OR_RETURN(protocol::ErrorMessage error, protocol::ErrorMessage::Decode(reply));
        if (error.code == "rate_limited" && waited_ms < 120'000) {
          std::this_thread::sleep_for(std::chrono::milliseconds(backoff_ms));
          waited_ms += backoff_ms;
          backoff_ms = std::min<int64_t>(backoff_ms * 2, 1000);
          continue;
        }
        return Unavailable("fetching artifact " + input["artifact"].dump() + ": " +
                           error.message);
      }
      if (reply.type != Type::kPull || reply.frames.size() != 1) {
        return Unavailable("unexpected reply while fetching an artifact");
      }
      bytes += reply.frames[0];
      if (reply.body.value("done", true)) break;
    }
  } catch (const zmq::error_t& e) {
    return Unavailable(std::string("fetching an artifact: ") + e.what());
  }
  if (Sha256Hex(bytes) != sha) return DataLoss("fetched artifact does not match " + sha);
  RETURN_IF_ERROR(WriteFileAtomic(path, bytes));
  return path;
}

void Worker::Impl::SendResult(Slot& s) {
  protocol::ResultMessage r;
  r.job = s.spec.job;
  r.attempt = s.spec.attempt;
  r.ok = s.status.ok();
  std::vector<std::string> frames;
  if (!s.status.ok()) {
    r.error = s.status.ToString();
    r.retryable = s.status.retryable();
  } else {
    for (const auto& m : s.metrics) {
      r.metrics.push_back({m.name, m.value,
                           m.scene.empty() ? std::nullopt : std::optional<std::string>(m.scene),
                           m.variant});
    }
    for (auto& a : s.artifacts) {
      a.sent_up_to = 0;  // a resend restarts the upload
      r.artifacts.push_back({a.art.name, a.art.kind, a.sha256, a.bytes, !a.chunked, a.art.scenes});
      if (!a.chunked) {
        if (!a.art.path.empty()) {
          auto bytes = ReadRange(a.art.path, 0, a.bytes);
          frames.push_back(bytes.ok() ? std::move(*bytes) : std::string());
        } else {
          frames.push_back(a.art.bytes);
        }
      }
    }
  }
  Send(r.Encode(std::move(frames)));
  s.result_sent = true;
  s.last_sent_ms = NowMs();
  if (options.on_result_sent) options.on_result_sent(s.spec.job, s.spec.attempt);
}

void Worker::Impl::SendChunks(Slot& s, const protocol::CreditMessage& credit) {
  const std::string& name = credit.name;
  const int64_t offset = credit.offset;
  const int64_t limit_chunks = credit.chunks;
  s.last_sent_ms = NowMs();  // an active upload is not resent from scratch
  for (auto& a : s.artifacts) {
    if (!a.chunked || a.art.name != name) continue;
    const int64_t chunk = static_cast<int64_t>(protocol::kChunkBytes);
    if (offset < a.sent_up_to - limit_chunks * chunk || offset > a.sent_up_to) {
      a.sent_up_to = offset;  // the scheduler restarted this artifact
    }
    int64_t end = std::min(a.bytes, offset + limit_chunks * chunk);
    while (a.sent_up_to < end) {
      int64_t len = std::min(chunk, a.bytes - a.sent_up_to);
      std::string data;
      if (!a.art.path.empty()) {
        auto r = ReadRange(a.art.path, a.sent_up_to, len);
        if (!r.ok()) {
          spdlog::error("worker {}: {}", options.id, r.status().ToString());
          return;
        }
        data = std::move(*r);
      } else {
        data = a.art.bytes.substr(static_cast<size_t>(a.sent_up_to), static_cast<size_t>(len));
      }
      Send(protocol::ChunkMessage{s.spec.job, s.spec.attempt, name, a.sent_up_to}.Encode(std::move(data)));
      a.sent_up_to += len;
    }
    return;
  }
}

}  // namespace fleetcal::worker
