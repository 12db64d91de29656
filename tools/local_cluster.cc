#include "tools/local_cluster.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include "common/fs.h"
#include "scheduler/client.h"
#include "tools/child_process.h"


namespace fleetcal::tools {

int FreeLoopbackPort() {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  socklen_t len = sizeof(a);
  int port = 0;
  if (fd >= 0 && ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len) == 0)
    port = ntohs(a.sin_port);
  if (fd >= 0) ::close(fd);
  return port;
}

std::string SelfExe() {
  char buf[4096];
  ssize_t n = ::readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n <= 0) return "fleetcal";
  buf[n] = 0;
  return buf;
}

StatusOr<pid_t> LocalCluster::Spawn(const std::vector<std::string>& args, const std::string& log) {
  return SpawnWithLog(args, log);
}

StatusOr<pid_t> SpawnWithLog(const std::vector<std::string>& args, const std::string& log) {
  return SpawnLogged(args, log);
}

Status LocalCluster::Start() {
  RETURN_IF_ERROR(MakeDirs(options_.dir));
  int port = FreeLoopbackPort();
  if (port == 0) return Unavailable("no free loopback port");
  endpoint_ = "tcp://127.0.0.1:" + std::to_string(port);
  const std::string exe = SelfExe();
  std::vector<std::string> sargs = {exe, "scheduler", "--db", db_path(), "--bind", endpoint_};
  if (!options_.http.empty()) {
    sargs.push_back("--http");
    sargs.push_back(options_.http);
  }
  for (const auto& a : options_.extra_scheduler_args) sargs.push_back(a);
  ASSIGN_OR_RETURN(scheduler_, Spawn(sargs, options_.dir + "/scheduler.log"));
  // Wait until the scheduler answers before starting workers.
  bool up = false;
  for (int i = 0; i < 100 && !up; ++i) {
    auto c = scheduler::Client::Connect(endpoint_, 500);
    if (c.ok() && (*c)->Request(protocol::Make(protocol::Type::kStatus, {{"limit", 1}})).ok()) up = true;
    int st = 0;
    if (::waitpid(scheduler_, &st, WNOHANG) == scheduler_) {
      scheduler_ = -1;
      return Internal("the scheduler exited at start-up; see " + options_.dir + "/scheduler.log");
    }
    if (!up) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  if (!up) return Unavailable("the scheduler did not answer on " + endpoint_);
  for (int w = 0; w < options_.workers; ++w) {
    std::vector<std::string> wargs = {exe, "worker", "--connect", endpoint_, "--device", options_.device,
                                      "--slots", std::to_string(options_.slots)};
    ASSIGN_OR_RETURN(pid_t pid, Spawn(wargs, options_.dir + "/worker" + std::to_string(w) + ".log"));
    workers_.push_back(pid);
  }
  return Status::Ok();
}

namespace {
void TermAndReap(std::vector<pid_t> pids, double grace_s) {
  for (pid_t p : pids)
    if (p > 0) ::kill(p, SIGTERM);
  auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(int(grace_s * 1000));
  for (pid_t& p : pids) {
    while (p > 0) {
      int st = 0;
      pid_t r = ::waitpid(p, &st, WNOHANG);
      if (r == p || r < 0) {
        p = -1;
        break;
      }
      if (std::chrono::steady_clock::now() > deadline) {
        ::kill(p, SIGKILL);
        ::waitpid(p, &st, 0);
        p = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
}
}  // namespace

void LocalCluster::Stop() {
  TermAndReap(workers_, 20);
  workers_.clear();
  if (scheduler_ > 0) TermAndReap({scheduler_}, 10);
  scheduler_ = -1;
}

LocalCluster::~LocalCluster() { Stop(); }

}  // namespace fleetcal::tools
