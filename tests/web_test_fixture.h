// The fixture of the web tests (web_test.cc, web_views_test.cc): `fleetcal
// scheduler --http` and test workers on loopback, runs submitted over the
// protocol, headless Chromium (one-shot, or over DevTools for a page watched
// over time), and readers of the rendered HTML.
#pragma once

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <thread>

// Eigen before httplib: glibc's <resolv.h>, which httplib includes, defines
// a macro `_res` that Eigen uses as a parameter name.
#include <Eigen/Core>
#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "common/protocol.h"
#include "jobs/eval/export.h"
#include "jobs/eval/metrics.h"
#include "scheduler/client.h"
#include "scheduler/metrics.h"
#include "tests/cli_json.h"
#include "tests/cdp_pipe.h"
#include "tests/process.h"

namespace fleetcal {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::Process;

// $FLEETCAL_CHROMIUM, else chromium / chromium-browser on the PATH.
inline std::string FindChromium() {
  if (const char* env = std::getenv("FLEETCAL_CHROMIUM"); env && *env) return env;
  const char* path = std::getenv("PATH");
  std::string dirs = path ? path : "/usr/bin:/bin";
  for (const char* name : {"chromium", "chromium-browser", "google-chrome"}) {
    size_t start = 0;
    while (start <= dirs.size()) {
      size_t end = dirs.find(':', start);
      if (end == std::string::npos) end = dirs.size();
      fs::path p = fs::path(dirs.substr(start, end - start)) / name;
      if (::access(p.c_str(), X_OK) == 0) return p.string();
      start = end + 1;
    }
  }
  return "";
}

inline std::string ReadAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The attribute `name` of the tag starting at `at` in `html`.
inline std::string Attr(const std::string& html, size_t at, const std::string& name) {
  const size_t end = html.find('>', at);
  const size_t p = html.find(" " + name + "=\"", at);
  if (p == std::string::npos || p > end) return "";
  const size_t v = p + name.size() + 3;
  return html.substr(v, html.find('"', v) - v);
}

// "z,x z,x ..." -> pairs.
inline std::vector<std::pair<double, double>> Points(const std::string& attr) {
  std::vector<std::pair<double, double>> out;
  std::istringstream in(attr);
  std::string pair;
  while (in >> pair) {
    const size_t comma = pair.find(',');
    out.push_back({std::stod(pair.substr(0, comma)), std::stod(pair.substr(comma + 1))});
  }
  return out;
}

// The polylines of class `cls` by data-series.
inline std::map<std::string, std::vector<std::pair<double, double>>> Polylines(const std::string& html,
                                                                        const std::string& cls) {
  std::map<std::string, std::vector<std::pair<double, double>>> out;
  for (size_t at = html.find("<polyline"); at != std::string::npos; at = html.find("<polyline", at + 1)) {
    if (Attr(html, at, "class") == cls) out[Attr(html, at, "data-series")] = Points(Attr(html, at, "points"));
  }
  return out;
}

// The HTML of the table row of `job` (class "job", data-job).
inline std::string JobRowHtml(const std::string& html, const std::string& job) {
  const size_t at = html.find("data-job=\"" + job + "\"");
  if (at == std::string::npos) return "";
  return html.substr(at, html.find("</tr>", at) - at);
}

class WebTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-web-" + RandomHex(4));
    fs::create_directories(dir_);
    db_ = (dir_ / "fleetcal.db").string();
    endpoint_ = "tcp://127.0.0.1:" + std::to_string(testing::FreePort());
    http_port_ = testing::FreePort();
  }
  void TearDown() override {
    workers_.clear();
    scheduler_.reset();
    if (!HasFailure()) {
      std::error_code ec;
      fs::remove_all(dir_, ec);
    } else {
      std::cerr << "logs kept in " << dir_ << "\n";
    }
  }

  void StartScheduler() {
    scheduler_ = std::make_unique<Process>();
    ASSERT_TRUE(scheduler_->Start(
        {FLEETCAL_BIN, "--log-level", "info", "scheduler", "--db", db_, "--bind", endpoint_,
         "--http", "127.0.0.1:" + std::to_string(http_port_), "--heartbeat-ms", "200",
         "--lease-ms", "3000", "--backoff-ms", "100"},
        (dir_ / "scheduler.log").string()));
  }
  void StartWorker(const std::string& id, int slots) {
    auto p = std::make_unique<Process>();
    ASSERT_TRUE(p->Start({TEST_WORKER_BIN, "--connect", endpoint_, "--id", id, "--slots",
                          std::to_string(slots), "--heartbeat-ms", "200", "--scratch",
                          (dir_ / "scratch" / id).string()},
                         (dir_ / (id + ".log")).string()));
    workers_[id] = std::move(p);
  }
  // SUBMIT straight over the protocol: `fleetcal submit` validates the run
  // config against the method's settings, and the sleep kind's settings
  // (sleep_ms, fail_attempts) are none of those.
  std::string Submit(int segments, const json& config, const std::string& tag = "web-test") {
    json body = {{"segments", json::array()}, {"config", config}, {"tag", tag},
                 {"kinds", {{"calibrate", "sleep"}, {"evaluate", "sleep"}}}};
    for (int i = 0; i < segments; ++i) {
      fs::create_directories(dir_ / "segs" / ("seg" + std::to_string(i)));
      body["segments"].push_back(
          {{"scene", "seg" + std::to_string(i)},
           {"path", (dir_ / "segs" / ("seg" + std::to_string(i))).string()}});
    }
    // The scheduler may still be starting: wait until it answers an idempotent
    // STATUS, then submit exactly once. Retrying SUBMIT itself could queue the
    // run twice when a slow reply times out.
    bool up = false;
    for (int i = 0; i < 100 && !up; ++i) {
      auto probe = scheduler::Client::Connect(endpoint_, 1000);
      up = probe.ok() && (*probe)->Request(protocol::Make(protocol::Type::kStatus, {{"limit", 1}})).ok();
      if (!up) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    auto client = scheduler::Client::Connect(endpoint_, 30'000);
    if (up && client.ok()) {
      auto reply = (*client)->Request(protocol::Make(protocol::Type::kSubmit, body));
      if (reply.ok()) return reply->body["run"].get<std::string>();
      ADD_FAILURE() << "submit failed: " << reply.status();
      return "";
    }
    ADD_FAILURE() << "the scheduler did not answer";
    return "";
  }
  int Cli(std::vector<std::string> args, std::string* out) {
    args.insert(args.begin(), {FLEETCAL_BIN, "--log-level", "error"});
    args.push_back("--connect");
    args.push_back(endpoint_);
    return testing::RunCommand(args, (dir_ / "cli.out").string(), out);
  }
  json CliJson(std::vector<std::string> args) {
    std::string out;
    const int rc = Cli(std::move(args), &out);
    return testing::CliJsonOutput(rc, out);
  }
  json WaitRun(const std::string& run, int timeout_s) {
    return testing::WaitForRunEnd([&] { return CliJson({"status", run, "--json"}); }, timeout_s);
  }
  std::string HttpGet(const std::string& path, int* status = nullptr) {
    httplib::Client c("127.0.0.1", http_port_);
    auto r = c.Get(path.c_str());
    if (status) *status = r ? r->status : -1;
    return r ? r->body : "";
  }
  // Runs headless Chromium with `action` ("--dump-dom" or "--screenshot=F").
  int Chromium(const std::string& chromium, const std::string& action, const std::string& url,
               std::string* out) {
    fs::path profile = dir_ / ("chromium-profile-" + RandomHex(3));
    fs::create_directories(profile);
    return testing::RunCommand(
        {chromium, "--headless", "--no-sandbox", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", "--user-data-dir=" + profile.string(), "--window-size=1280,900",
         action, url},
        (dir_ / "chromium.out").string(), out, 90'000);
  }

  // Opens `path` of the web page in `browser` (headless Chromium over
  // DevTools); the page's session, "" when it did not load.
  std::string OpenPage(testing::CdpBrowser* browser, const std::string& chromium, const std::string& path) {
    const fs::path profile = dir_ / ("cdp-profile-" + RandomHex(3));
    fs::create_directories(profile);
    if (!browser->Start(chromium, profile.string(), "http://127.0.0.1:" + std::to_string(http_port_) + path,
                        (dir_ / "cdp.log").string())) {
      return "";
    }
    std::string session;
    for (int i = 0; i < 100; ++i) {
      if (session.empty()) session = browser->AttachToPage();
      // Until the page itself has loaded: the tab starts on about:blank, complete at once.
      if (!session.empty() &&
          browser->Evaluate(session, "document.readyState === 'complete' && location.protocol === 'http:'") == true) {
        return session;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return "";
  }
  // The first value of `expression` in the page that is neither null nor
  // false, polled for up to `timeout_ms`; null when none came.
  json WaitForValue(testing::CdpBrowser& browser, const std::string& session, const std::string& expression,
                    int timeout_ms = 30'000) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
    while (std::chrono::steady_clock::now() < end) {
      json v = browser.Evaluate(session, expression);
      if (!v.is_null() && v != false) return v;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return nullptr;
  }

  fs::path dir_;
  std::string db_;
  std::string endpoint_;
  int http_port_ = 0;
  std::unique_ptr<Process> scheduler_;
  std::map<std::string, std::unique_ptr<Process>> workers_;
};

}  // namespace fleetcal
