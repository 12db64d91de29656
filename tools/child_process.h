// A child process started with posix_spawn (stdin from /dev/null, output
// appended to log files) and always killed and reaped by the destructor, so
// nothing it started outlives its owner. Used by `fleetcal chaos`,
// `LocalCluster` (SpawnLogged) and the integration tests (tests/process.h).
#pragma once

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "common/status.h"

extern char** environ;

namespace fleetcal::tools {

// SIGINT and SIGTERM, the signals that stop (drain) our processes.
inline sigset_t StopSignalSet() {
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGINT);
  sigaddset(&set, SIGTERM);
  return set;
}

// Installs `handler` for SIGINT and SIGTERM, then unblocks both. A process
// started by SpawnLogged begins with them blocked, so a SIGTERM sent while it
// still loads its libraries (libtorch takes ~0.3 s) waits, pending, until it
// can drain instead of killing it; its main calls this first.
inline void CatchStopSignals(void (*handler)(int)) {
  struct sigaction sa {};
  sa.sa_handler = handler;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  const sigset_t set = StopSignalSet();
  sigprocmask(SIG_UNBLOCK, &set, nullptr);
}

// Starts `args` (args[0] a path); stdout to `log`, stderr to `err_log`
// (empty: also `log`), both appended. The child starts with SIGINT and
// SIGTERM blocked and default actions: the programs spawned here (fleetcal,
// the test worker) unblock them once their handlers are in
// (CatchStopSignals).
inline StatusOr<pid_t> SpawnLogged(const std::vector<std::string>& args, const std::string& log,
                                   const std::string& err_log = "") {
  if (args.empty()) return InvalidArgument("spawn: no program given");
  std::vector<char*> argv;
  for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  if (err_log.empty()) {
    posix_spawn_file_actions_adddup2(&fa, 1, 2);
  } else {
    posix_spawn_file_actions_addopen(&fa, 2, err_log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  }
  posix_spawnattr_t attr;
  posix_spawnattr_init(&attr);
  // Blocked, with their default actions, until the child's main unblocks them.
  const sigset_t stop = StopSignalSet();
  posix_spawnattr_setsigmask(&attr, &stop);
  posix_spawnattr_setsigdefault(&attr, &stop);
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
  pid_t pid = -1;
  int rc = posix_spawn(&pid, argv[0], &fa, &attr, argv.data(), environ);
  posix_spawnattr_destroy(&attr);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) return Internal("cannot start " + args[0] + ": " + std::strerror(rc));
  return pid;
}

class ChildProcess {
 public:
  ChildProcess() = default;
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;
  ~ChildProcess() { Kill(); }

  Status Start(const std::vector<std::string>& args, const std::string& log,
               const std::string& err_log = "") {
    Kill();
    ASSIGN_OR_RETURN(pid_, SpawnLogged(args, log, err_log));
    exit_code_ = -1;
    return Status::Ok();
  }
  void Signal(int sig) {
    if (pid_ > 0) ::kill(pid_, sig);
  }
  // Whether it still runs (reaps it when it has exited).
  bool Alive() {
    if (pid_ <= 0) return false;
    int st = 0;
    if (::waitpid(pid_, &st, WNOHANG) == pid_) {
      pid_ = -1;
      exit_code_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
      return false;
    }
    return true;
  }
  // Waits up to `timeout_ms` for the exit; its code (128 + signal when
  // killed), or -1 while it still runs.
  int Wait(int timeout_ms) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (Alive()) {
      if (std::chrono::steady_clock::now() >= end) return -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return exit_code_;
  }
  void Kill() {
    if (pid_ <= 0) return;
    ::kill(pid_, SIGKILL);
    int st = 0;
    ::waitpid(pid_, &st, 0);
    pid_ = -1;
    exit_code_ = 137;
  }
  // SIGTERM, then the exit code; SIGKILL (and -1) after `grace_ms`.
  int Terminate(int grace_ms) {
    if (pid_ <= 0) return exit_code_;
    Signal(SIGTERM);
    int code = Wait(grace_ms);
    if (code != -1) return code;
    Kill();
    return -1;
  }
  bool running() const { return pid_ > 0; }
  int exit_code() const { return exit_code_; }

 private:
  pid_t pid_ = -1;
  int exit_code_ = -1;
};

}  // namespace fleetcal::tools
