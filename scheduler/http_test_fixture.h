// The fixture of the HTTP side's in-process tests: a store written as the
// scheduler would, a SnapshotBoard the test publishes to, and the server on a
// free loopback port, read with cpp-httplib's client. Shared by
// http_server_test.cc and run_page_test.cc.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <string>

#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include "common/ids.h"
#include "scheduler/http_server.h"
#include "scheduler/metrics.h"
#include "scheduler/snapshot.h"
#include "storage/store.h"

namespace fleetcal::scheduler {

class HttpTestBase : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("fleetcal_http_test_" + RandomHex(6));
    std::filesystem::create_directories(dir_);
    db_ = (dir_ / "fleetcal.db").string();
    storage::StoreOptions so;
    so.path = db_;
    auto s = storage::Store::Open(so);
    ASSERT_TRUE(s.ok()) << s.status();
    store_ = std::move(*s);
  }
  void TearDown() override {
    server_.reset();
    store_.reset();
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  void Serve(const Snapshot& s) {
    board_.Publish(std::make_shared<Snapshot>(s));
    HttpOptions o;
    o.address = "127.0.0.1:0";
    o.db = db_;
    auto server = HttpServer::Start(o, &board_, &metrics_);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    client_ = std::make_unique<httplib::Client>("127.0.0.1", server_->port());
  }

  httplib::Result Get(const std::string& path) { return client_->Get(path.c_str()); }
  nlohmann::json GetJson(const std::string& path) {
    auto r = Get(path);
    if (!r || r->status != 200) return nlohmann::json();
    return nlohmann::json::parse(r->body, nullptr, false);
  }

  std::filesystem::path dir_;
  std::string db_;
  std::unique_ptr<storage::Store> store_;
  SnapshotBoard board_;
  Metrics metrics_;
  std::unique_ptr<HttpServer> server_;
  std::unique_ptr<httplib::Client> client_;
};

}  // namespace fleetcal::scheduler
