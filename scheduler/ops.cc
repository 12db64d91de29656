#include "scheduler/ops.h"

#include "scheduler/job_table.h"

namespace fleetcal::scheduler {

StatusOr<std::unique_ptr<Ops>> Ops::Start(const std::string& http, const std::string& db,
                                          const std::string& endpoint) {
  std::unique_ptr<Ops> ops(new Ops(endpoint));
  if (!http.empty()) {
    HttpOptions o;
    o.address = http;
    o.db = db;
    ASSIGN_OR_RETURN(ops->http_, HttpServer::Start(o, &ops->board_, &ops->metrics_));
  }
  return ops;
}

Ops::~Ops() { http_.reset(); }

void Ops::OnDispatch(const std::vector<Assignment>& assignments) {
  for (const auto& a : assignments) metrics_.ObserveDispatch(a.job);
}

void Ops::MaybePublish(const JobTable& table, int64_t now_ms) {
  if (now_ms - last_publish_ms_ < kPublishMs && last_publish_ms_ != 0) return;
  last_publish_ms_ = now_ms;
  auto snapshot = TakeSnapshot(table, now_ms, endpoint_);
  metrics_.TrackStages(*snapshot);
  board_.Publish(std::move(snapshot));
}

}  // namespace fleetcal::scheduler
