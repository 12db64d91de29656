// The fault proxy itself: bytes through it arrive intact and in order under
// latency, jitter and a bandwidth cap; a partition holds them with the
// connection open; a reset reaches the client as ECONNRESET.
#include "tests/fault_proxy.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <random>
#include <string>
#include <thread>

#include <gtest/gtest.h>

namespace fleetcal::testing {
namespace {

// An upstream that echoes every byte back, one connection at a time.
class EchoServer {
 public:
  EchoServer() {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof(addr);
    if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || ::listen(fd_, 8) != 0 ||
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len) != 0)
      return;
    port_ = ntohs(addr.sin_port);
    thread_ = std::thread([this] {
      while (!stop_) {
        pollfd p{fd_, POLLIN, 0};
        if (::poll(&p, 1, 50) <= 0) continue;
        int c = ::accept(fd_, nullptr, nullptr);
        if (c < 0) continue;
        char buf[8192];
        for (;;) {
          pollfd q{c, POLLIN, 0};
          if (stop_) break;
          if (::poll(&q, 1, 50) <= 0) continue;
          ssize_t n = ::recv(c, buf, sizeof(buf), 0);
          if (n <= 0) break;
          for (ssize_t sent = 0; sent < n;) {
            ssize_t m = ::send(c, buf + sent, n - sent, MSG_NOSIGNAL);
            if (m <= 0) break;
            sent += m;
          }
        }
        ::close(c);
      }
    });
  }
  ~EchoServer() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
    ::close(fd_);
  }
  int port() const { return port_; }

 private:
  int fd_ = -1, port_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

int ConnectTo(int port) {
  int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = htons(static_cast<uint16_t>(port));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

// Reads exactly n bytes (or fewer on EOF, error or `timeout_ms` of silence).
std::string ReadBytes(int fd, size_t n, int timeout_ms) {
  std::string out;
  char buf[8192];
  while (out.size() < n) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, timeout_ms) <= 0) break;
    ssize_t m = ::recv(fd, buf, std::min(sizeof(buf), n - out.size()), 0);
    if (m <= 0) break;
    out.append(buf, static_cast<size_t>(m));
  }
  return out;
}

void SendAll(int fd, const std::string& s) {
  for (size_t sent = 0; sent < s.size();) {
    ssize_t m = ::send(fd, s.data() + sent, s.size() - sent, MSG_NOSIGNAL);
    ASSERT_GT(m, 0) << strerror(errno);
    sent += static_cast<size_t>(m);
  }
}

TEST(FaultProxyTest, BytesArriveIntactAndInOrderThroughLatencyJitterAndABandwidthCap) {
  EchoServer echo;
  FaultProxy proxy(echo.port(), 3);
  ASSERT_TRUE(proxy.ok());
  proxy.SetLink({20, 15, 400e3});
  int fd = ConnectTo(proxy.port());
  ASSERT_GE(fd, 0);
  std::string data(150'000, '\0');
  std::mt19937 rng(5);
  for (char& c : data) c = static_cast<char>(rng());
  // Written from another thread: the cap pushes back on the writer.
  std::thread writer([&] { SendAll(fd, data); });
  const std::string back = ReadBytes(fd, data.size(), 5000);
  writer.join();
  EXPECT_EQ(back.size(), data.size());
  EXPECT_TRUE(back == data) << "reordered or corrupted bytes";
  EXPECT_EQ(proxy.connections_accepted(), 1);
  // The counter moves just after the send that delivered the bytes.
  for (int i = 0; i < 500 && proxy.bytes_forwarded() < static_cast<int64_t>(2 * data.size()); ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  EXPECT_EQ(proxy.bytes_forwarded(), static_cast<int64_t>(2 * data.size()));
  ::close(fd);
}

TEST(FaultProxyTest, APartitionHoldsEveryByteWithTheConnectionOpenUntilItHeals) {
  EchoServer echo;
  FaultProxy proxy(echo.port());
  ASSERT_TRUE(proxy.ok());
  int fd = ConnectTo(proxy.port());
  ASSERT_GE(fd, 0);
  SendAll(fd, "before");
  ASSERT_EQ(ReadBytes(fd, 6, 5000), "before");
  proxy.Partition(true);
  SendAll(fd, "during");  // the client's TCP accepts it: nothing looks wrong
  EXPECT_EQ(ReadBytes(fd, 6, 400), "") << "a partition forwards nothing";
  EXPECT_EQ(proxy.open_connections(), 1);
  const int64_t forwarded = proxy.bytes_forwarded();
  // A connection made during the partition is accepted and held the same way.
  int late = ConnectTo(proxy.port());
  ASSERT_GE(late, 0);
  SendAll(late, "late");
  EXPECT_EQ(ReadBytes(late, 4, 300), "");
  EXPECT_EQ(proxy.bytes_forwarded(), forwarded);
  proxy.Partition(false);
  EXPECT_EQ(ReadBytes(fd, 6, 5000), "during") << "healed: the held bytes go on";
  ::close(fd);
  EXPECT_EQ(ReadBytes(late, 4, 5000), "late");
  ::close(late);
}

TEST(FaultProxyTest, AResetReachesTheClientAsConnectionResetAndNewConnectionsWork) {
  EchoServer echo;
  FaultProxy proxy(echo.port());
  ASSERT_TRUE(proxy.ok());
  int fd = ConnectTo(proxy.port());
  ASSERT_GE(fd, 0);
  SendAll(fd, "ping");
  ASSERT_EQ(ReadBytes(fd, 4, 5000), "ping");
  proxy.ResetAll();
  EXPECT_EQ(proxy.open_connections(), 0);
  char c;
  pollfd p{fd, POLLIN, 0};
  ASSERT_GT(::poll(&p, 1, 5000), 0);
  EXPECT_EQ(::recv(fd, &c, 1, 0), -1);
  EXPECT_EQ(errno, ECONNRESET);
  ::close(fd);
  int again = ConnectTo(proxy.port());
  ASSERT_GE(again, 0);
  SendAll(again, "pong");
  EXPECT_EQ(ReadBytes(again, 4, 5000), "pong");
  ::close(again);
}

TEST(FaultProxyTest, WithNothingUpstreamAConnectionIsRefused) {
  int upstream_port;
  {
    EchoServer gone;
    upstream_port = gone.port();
  }
  FaultProxy proxy(upstream_port);
  ASSERT_TRUE(proxy.ok());
  int fd = ConnectTo(proxy.port());
  ASSERT_GE(fd, 0);  // the proxy's own port accepts...
  char c;
  pollfd p{fd, POLLIN, 0};
  ASSERT_GT(::poll(&p, 1, 5000), 0);
  EXPECT_LE(::recv(fd, &c, 1, 0), 0) << "...and resets: no upstream to talk to";
  ::close(fd);
}

}  // namespace
}  // namespace fleetcal::testing
