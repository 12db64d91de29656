#include "scheduler/spool_finisher.h"

#include <sys/eventfd.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace fleetcal::scheduler {

StatusOr<std::unique_ptr<SpoolFinisher>> SpoolFinisher::Start() {
  std::unique_ptr<SpoolFinisher> f(new SpoolFinisher());
  f->wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (f->wake_fd_ < 0) {
    return Internal(std::string("scheduler: eventfd for the spool finisher: ") +
                    std::strerror(errno));
  }
  f->thread_ = std::thread([p = f.get()] { p->Run(); });
  return f;
}

SpoolFinisher::~SpoolFinisher() {
  {
    std::lock_guard<std::mutex> l(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  if (wake_fd_ >= 0) ::close(wake_fd_);
}

void SpoolFinisher::Submit(Task task) {
  {
    std::lock_guard<std::mutex> l(mu_);
    tasks_.push_back(std::move(task));
  }
  cv_.notify_one();
}

std::vector<SpoolFinisher::Done> SpoolFinisher::TakeDone() {
  uint64_t n = 0;
  while (::read(wake_fd_, &n, sizeof(n)) > 0) {
  }
  std::lock_guard<std::mutex> l(mu_);
  std::vector<Done> out;
  out.swap(done_);
  return out;
}

void SpoolFinisher::Run() {
  std::unique_lock<std::mutex> l(mu_);
  while (true) {
    cv_.wait(l, [this] { return stop_ || !tasks_.empty(); });
    if (tasks_.empty()) return;  // stop, and nothing left to finish
    Task t = std::move(tasks_.front());
    tasks_.pop_front();
    l.unlock();
    Done d;
    d.job = std::move(t.job);
    d.attempt = t.attempt;
    d.name = std::move(t.name);
    d.status = t.spool->Finish(t.expected_sha256).status();
    t.spool.reset();  // an unfinished temporary goes now
    l.lock();
    done_.push_back(std::move(d));
    uint64_t one = 1;
    ssize_t w = ::write(wake_fd_, &one, sizeof(one));
    (void)w;  // a full counter still reads as readable
  }
}

}  // namespace fleetcal::scheduler
