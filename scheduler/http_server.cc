#include "scheduler/http_server.h"

#include <cctype>
#include <chrono>
#include <mutex>
#include <thread>

#include <httplib.h>
#include <spdlog/spdlog.h>

#include "scheduler/metrics.h"
#include "scheduler/snapshot.h"
#include "scheduler/web_artifacts.h"
#include "scheduler/web_page.h"
#include "storage/store.h"

namespace fleetcal::scheduler {

using nlohmann::json;

Status HttpOptions::Check() const {
  RETURN_IF_ERROR(ParseHttpAddress(address).status());
  if (db.empty()) return InvalidArgument("http: the store path is empty");
  if (refresh_s < 0) return InvalidArgument("http: the refresh interval must be >= 0");
  if (threads < 1) return InvalidArgument("http: at least one handler thread is needed");
  if (runs_on_page < 1 || log_lines < 1) return InvalidArgument("http: page limits must be >= 1");
  return Status::Ok();
}

StatusOr<std::pair<std::string, int>> ParseHttpAddress(const std::string& address) {
  std::string host = "127.0.0.1";
  std::string port = address;
  const size_t colon = address.rfind(':');
  if (colon != std::string::npos) {
    if (colon > 0) host = address.substr(0, colon);
    port = address.substr(colon + 1);
  }
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  int p = -1;
  try {
    size_t used = 0;
    p = std::stoi(port, &used);
    if (used != port.size()) p = -1;
  } catch (const std::exception&) {
    p = -1;
  }
  if (p < 0 || p > 65535) {
    return InvalidArgument("http: '" + address + "' is not HOST:PORT (e.g. 127.0.0.1:8080)");
  }
  return std::make_pair(host, p);
}

struct HttpServer::Impl {
  HttpOptions options;
  const SnapshotBoard* board = nullptr;
  Metrics* metrics = nullptr;
  std::string host;
  int port = 0;
  httplib::Server server;
  std::thread thread;
  std::mutex store_mu;  // the Store is not thread-safe; handlers share it
  std::unique_ptr<storage::Store> store;  // GUARDED_BY(store_mu)
  web::RunCounts run_counts;              // GUARDED_BY(store_mu)

  void Routes();
  void Html(httplib::Response& res, const StatusOr<std::string>& page);
  void Json(httplib::Response& res, const StatusOr<json>& body);
  void Artifact(const std::string& id, httplib::Response& res);
  std::string ScrapeMetrics();
};

namespace {

StatusOr<web::JobPageQuery> JobPageOf(const httplib::Request& req) {
  return web::ParseJobPageQuery(req.get_param_value("state"), req.get_param_value("scene"),
                                req.get_param_value("page"), req.get_param_value("per_page"));
}

int HttpStatusFor(const Status& st) {
  switch (st.code()) {
    case StatusCode::kNotFound: return 404;
    case StatusCode::kInvalidArgument: return 400;
    default: return 500;
  }
}

}  // namespace

void HttpServer::Impl::Html(httplib::Response& res, const StatusOr<std::string>& page) {
  if (page.ok()) {
    res.set_content(*page, "text/html; charset=utf-8");
    return;
  }
  res.status = HttpStatusFor(page.status());
  res.set_content(web::RenderErrorHtml(res.status, page.status().message()),
                  "text/html; charset=utf-8");
}

void HttpServer::Impl::Json(httplib::Response& res, const StatusOr<json>& body) {
  if (body.ok()) {
    res.set_content(body->dump(), "application/json");
    return;
  }
  res.status = HttpStatusFor(body.status());
  json err = {{"error", {{"code", StatusCodeName(body.status().code())},
                         {"message", body.status().message()}}}};
  res.set_content(err.dump(), "application/json");
}

void HttpServer::Impl::Artifact(const std::string& id, httplib::Response& res) {
  const int64_t n = web::ParseWholeNumber(id).value_or(0);
  if (n <= 0) return Html(res, InvalidArgument("'" + id + "' is not an artifact id"));
  storage::ArtifactRecord art;
  StatusOr<std::string> bytes = NotFound("");
  {
    std::lock_guard<std::mutex> l(store_mu);
    auto a = store->GetArtifact(n);
    if (!a.ok()) return Html(res, a.status());
    art = *a;
    // ReadBlob re-hashes the bytes: a corrupt blob is refused, never sent.
    bytes = store->ReadBlob(art.sha256);
  }
  if (!bytes.ok()) {
    spdlog::error("http: artifact {} ({}) not sent: {}", art.id, art.name,
                  bytes.status().ToString());
    return Html(res, Internal("artifact " + std::to_string(art.id) + " (" + art.name +
                              ") cannot be sent: " + bytes.status().message()));
  }
  // The name comes from a worker: only plain characters go into the header.
  std::string filename = art.name;
  for (char& c : filename) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '.' && c != '-' && c != '_') c = '_';
  }
  res.set_header("Content-Disposition", "attachment; filename=\"" + filename + "\"");
  res.set_header("X-Fleetcal-SHA256", art.sha256);
  res.set_header("ETag", "\"" + art.sha256 + "\"");
  res.set_content(std::move(*bytes), "application/octet-stream");
}

std::string HttpServer::Impl::ScrapeMetrics() {
  auto live = board->Get();
  ScrapeState s;
  for (const auto& w : live->workers) {
    ++s.workers_connected;
    s.worker_slots += w.slots;
  }
  s.jobs_ready = live->ready;
  {
    std::lock_guard<std::mutex> l(store_mu);
    // Per run, so that succeeded runs come from the cache: a scrape reads
    // the jobs of unfinished (and failed or cancelled) runs only.
    auto runs = store->ListRuns("", 0);
    if (runs.ok()) {
      for (const auto& r : *runs) {
        auto c = run_counts.Get(*store, *live, r);
        if (!c.ok()) {
          spdlog::warn("http: /metrics: run {}: {}", r.id, c.status().ToString());
          continue;
        }
        for (const auto& [key, n] : *c) s.jobs[key] += n;
      }
    } else {
      spdlog::warn("http: /metrics: runs: {}", runs.status().ToString());
    }
    auto bytes = store->ArtifactBytes();
    if (bytes.ok()) s.artifact_bytes = *bytes;
  }
  return metrics->Render(s);
}

void HttpServer::Impl::Routes() {
  const int refresh = options.refresh_s;
  server.Get("/", [this, refresh](const httplib::Request&, httplib::Response& res) {
    auto live = board->Get();
    std::lock_guard<std::mutex> l(store_mu);
    auto runs = web::RunsView(*store, *live, options.runs_on_page, &run_counts);
    if (!runs.ok()) return Html(res, runs.status());
    auto trends = web::TrendsView(*store, 60);
    if (!trends.ok()) return Html(res, trends.status());
    Html(res, web::RenderIndexHtml(*runs, *trends, *live, refresh));
  });
  server.Get(R"(/runs/([^/]+))", [this, refresh](const httplib::Request& req,
                                                 httplib::Response& res) {
    auto page = JobPageOf(req);
    if (!page.ok()) return Html(res, page.status());
    auto live = board->Get();
    std::lock_guard<std::mutex> l(store_mu);
    auto run = web::RunView(*store, *live, req.matches[1], *page);
    if (!run.ok()) return Html(res, run.status());
    Html(res, web::RenderRunHtml(*run, refresh));
  });
  server.Get(R"(/jobs/([^/]+))", [this, refresh](const httplib::Request& req,
                                                 httplib::Response& res) {
    auto live = board->Get();
    std::lock_guard<std::mutex> l(store_mu);
    auto job = web::JobView(*store, *live, req.matches[1], options.log_lines);
    if (!job.ok()) return Html(res, job.status());
    Html(res, web::RenderJobHtml(*job, refresh));
  });
  server.Get(R"(/scenes/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard<std::mutex> l(store_mu);
    auto scene = web::SceneView(*store, req.matches[1]);
    if (!scene.ok()) return Html(res, scene.status());
    Html(res, web::RenderSceneHtml(*scene));
  });
  server.Get(R"(/artifacts/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
    Artifact(req.matches[1], res);
  });
  server.Get("/api/runs", [this](const httplib::Request&, httplib::Response& res) {
    auto live = board->Get();
    std::lock_guard<std::mutex> l(store_mu);
    Json(res, web::RunsView(*store, *live, options.runs_on_page, &run_counts));
  });
  server.Get(R"(/api/runs/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
    auto page = JobPageOf(req);
    if (!page.ok()) return Json(res, page.status());
    auto live = board->Get();
    std::lock_guard<std::mutex> l(store_mu);
    Json(res, web::RunView(*store, *live, req.matches[1], *page));
  });
  server.Get(R"(/api/jobs/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
    auto live = board->Get();
    std::lock_guard<std::mutex> l(store_mu);
    Json(res, web::JobView(*store, *live, req.matches[1], options.log_lines));
  });
  server.Get(R"(/api/jobs/([^/]+)/cloud)", [this](const httplib::Request& req,
                                                httplib::Response& res) {
    auto max_points = web::ParseMaxPoints(req.get_param_value("max_points"));
    if (!max_points.ok()) return Json(res, max_points.status());
    std::lock_guard<std::mutex> l(store_mu);
    Json(res, web::PointCloudView(*store, req.matches[1], *max_points));
  });
  server.Get(R"(/api/scenes/([^/]+))", [this](const httplib::Request& req,
                                              httplib::Response& res) {
    std::lock_guard<std::mutex> l(store_mu);
    Json(res, web::SceneView(*store, req.matches[1]));
  });
  server.Get("/compare", [this](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard<std::mutex> l(store_mu);
    auto c = web::CompareView(*store, req.get_param_value("a"), req.get_param_value("b"));
    if (!c.ok()) return Html(res, c.status());
    Html(res, web::RenderCompareHtml(*c));
  });
  server.Get("/api/compare", [this](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard<std::mutex> l(store_mu);
    Json(res, web::CompareView(*store, req.get_param_value("a"), req.get_param_value("b")));
  });
  server.Get("/api/trends", [this](const httplib::Request&, httplib::Response& res) {
    std::lock_guard<std::mutex> l(store_mu);
    Json(res, web::TrendsView(*store, 60));
  });
  server.Get("/metrics", [this](const httplib::Request&, httplib::Response& res) {
    res.set_content(ScrapeMetrics(), "text/plain; version=0.0.4; charset=utf-8");
  });
  server.Get("/healthz", [](const httplib::Request&, httplib::Response& res) {
    res.set_content("ok\n", "text/plain");
  });
}

HttpServer::HttpServer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

HttpServer::~HttpServer() {
  impl_->server.stop();
  if (impl_->thread.joinable()) impl_->thread.join();
}

int HttpServer::port() const { return impl_->port; }

std::string HttpServer::url() const {
  const bool v6 = impl_->host.find(':') != std::string::npos;
  return "http://" + (v6 ? "[" + impl_->host + "]" : impl_->host) + ":" +
         std::to_string(impl_->port);
}

StatusOr<std::unique_ptr<HttpServer>> HttpServer::Start(const HttpOptions& options,
                                                        const SnapshotBoard* board,
                                                        Metrics* metrics) {
  RETURN_IF_ERROR(options.Check());
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  impl->board = board;
  impl->metrics = metrics;
  ASSIGN_OR_RETURN(auto hp, ParseHttpAddress(options.address));
  impl->host = hp.first;
  storage::StoreOptions so;
  so.path = options.db;
  so.read_only = true;
  ASSIGN_OR_RETURN(impl->store, storage::Store::Open(so));
  const int threads = options.threads;
  impl->server.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  impl->Routes();
  if (hp.second == 0) {
    impl->port = impl->server.bind_to_any_port(impl->host);
  } else {
    impl->port = impl->server.bind_to_port(impl->host, hp.second) ? hp.second : -1;
  }
  if (impl->port <= 0) {
    return Unavailable("http: cannot listen on " + options.address +
                       " (address in use, or not an address of this host)");
  }
  Impl* raw = impl.get();
  impl->thread = std::thread([raw] {
    if (!raw->server.listen_after_bind()) spdlog::error("http: the server stopped with an error");
  });
  // stop() before the thread entered its accept loop would be lost (and the
  // join would hang): return only once it is running.
  for (int i = 0; i < 2000 && !impl->server.is_running(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  auto server = std::unique_ptr<HttpServer>(new HttpServer(std::move(impl)));
  if (server->impl_->host != "127.0.0.1" && server->impl_->host != "localhost" &&
      server->impl_->host != "::1") {
    spdlog::warn("http: serving on {} without authentication (read-only)", server->url());
  }
  spdlog::info("scheduler: web page and /metrics at {}/", server->url());
  return server;
}

}  // namespace fleetcal::scheduler
