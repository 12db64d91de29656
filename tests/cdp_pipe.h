// Headless Chromium driven over the DevTools protocol on a pipe
// (--remote-debugging-pipe: commands on fd 3, replies on fd 4, each message
// NUL-terminated), for tests that watch one page over time: evaluating
// script in the same document twice tells an in-place update from a reload.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fleetcal::testing {

class CdpBrowser {
 public:
  CdpBrowser() = default;
  CdpBrowser(const CdpBrowser&) = delete;
  CdpBrowser& operator=(const CdpBrowser&) = delete;
  ~CdpBrowser() {
    if (pid_ > 0) {
      ::kill(-pid_, SIGTERM);  // its own process group: the browser and its helpers
      int status = 0;
      ::waitpid(pid_, &status, 0);
    }
    if (to_ >= 0) ::close(to_);
    if (from_ >= 0) ::close(from_);
  }

  // Starts `chromium` on `url`; output goes to `log`.
  bool Start(const std::string& chromium, const std::string& profile, const std::string& url,
             const std::string& log) {
    int in[2], out[2];
    if (::pipe(in) != 0 || ::pipe(out) != 0) return false;
    pid_ = ::fork();
    if (pid_ < 0) return false;
    if (pid_ == 0) {
      ::setpgid(0, 0);
      // Out of the way of 3 and 4 first, so that neither dup2 clobbers the other.
      const int r = ::fcntl(in[0], F_DUPFD, 10), w = ::fcntl(out[1], F_DUPFD, 10);
      ::dup2(r, 3);
      ::dup2(w, 4);
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      ::dup2(fd, 1);
      ::dup2(fd, 2);
      for (int f = 5; f < 256; ++f) ::close(f);
      std::vector<std::string> args = {chromium, "--headless", "--no-sandbox", "--disable-gpu",
                                       "--disable-background-networking", "--disable-component-update",
                                       "--disable-sync", "--no-first-run", "--remote-debugging-pipe",
                                       "--user-data-dir=" + profile, "--window-size=1280,900", url};
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    ::close(in[0]);
    ::close(out[1]);
    to_ = in[1];
    from_ = out[0];
    return true;
  }

  // Sends one command and waits for its reply (events in between are
  // dropped); null on timeout or a closed pipe.
  nlohmann::json Call(const std::string& method, const nlohmann::json& params,
                      const std::string& session = "", int timeout_ms = 20'000) {
    nlohmann::json msg = {{"id", ++next_id_}, {"method", method}, {"params", params}};
    if (!session.empty()) msg["sessionId"] = session;
    const std::string text = msg.dump() + std::string(1, '\0');
    if (::write(to_, text.data(), text.size()) != static_cast<ssize_t>(text.size())) return nullptr;
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      for (size_t nul; (nul = buffer_.find('\0')) != std::string::npos;) {
        auto reply = nlohmann::json::parse(buffer_.substr(0, nul), nullptr, false);
        buffer_.erase(0, nul + 1);
        if (reply.is_object() && reply.value("id", -1) == next_id_) return reply;
      }
      pollfd p{from_, POLLIN, 0};
      if (::poll(&p, 1, 200) <= 0) continue;
      char chunk[65536];
      const ssize_t n = ::read(from_, chunk, sizeof(chunk));
      if (n <= 0) return nullptr;
      buffer_.append(chunk, static_cast<size_t>(n));
    }
    return nullptr;
  }

  // Attaches to the first page; its session id, or "" when there is none yet.
  std::string AttachToPage() {
    nlohmann::json targets = Call("Target.getTargets", nlohmann::json::object());
    if (!targets.is_object()) return "";
    for (const auto& t : targets["result"]["targetInfos"]) {
      if (t.value("type", "") != "page") continue;
      nlohmann::json a = Call("Target.attachToTarget", {{"targetId", t["targetId"]}, {"flatten", true}});
      if (a.is_object() && a.contains("result")) return a["result"].value("sessionId", "");
    }
    return "";
  }

  // The value of `expression` in the page, null when it threw or timed out.
  nlohmann::json Evaluate(const std::string& session, const std::string& expression) {
    nlohmann::json r = Call("Runtime.evaluate", {{"expression", expression}, {"returnByValue", true}},
                            session);
    if (!r.is_object() || !r.contains("result") || r["result"].contains("exceptionDetails")) return nullptr;
    return r["result"]["result"].value("value", nlohmann::json());
  }

 private:
  pid_t pid_ = -1;
  int to_ = -1, from_ = -1;
  int next_id_ = 0;
  std::string buffer_;
};

}  // namespace fleetcal::testing
