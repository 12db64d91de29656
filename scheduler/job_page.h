// Which page of a run's jobs a reader asks for: the run page's
// /runs/RUN?state=failed&scene=S&page=N (and /api/runs/RUN with the same
// query), so that a run of 200,000 jobs is read and rendered a page at a time.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "common/status.h"
#include "storage/store.h"

namespace fleetcal::scheduler::web {

inline constexpr int64_t kJobsPerPage = 100;
inline constexpr int64_t kMaxJobsPerPage = 1000;

struct JobPageQuery {
  storage::JobFilter filter;
  int64_t page = 1;  // 1-based
  int64_t per_page = kJobsPerPage;
  // The query string of page `page` with the same filter ("" for the
  // unfiltered first page), e.g. "?state=failed&scene=s1&page=2".
  std::string QueryString(int64_t page) const;
};

// One job state named in request parameter `param` (the run page's `state`,
// STATUS's `states`); a name that is none is InvalidArgument naming both.
StatusOr<storage::JobState> ParseStateParam(const std::string& param, const std::string& name);

// A URL's decimal number, nullopt when the text is anything else.
std::optional<int64_t> ParseWholeNumber(const std::string& text);

// From the URL's parameters, each "" when absent: `state` a comma-separated
// list of state names, `page` >= 1, `per_page` 1..kMaxJobsPerPage. A bad
// value is InvalidArgument naming the parameter.
StatusOr<JobPageQuery> ParseJobPageQuery(const std::string& state, const std::string& scene,
                                         const std::string& page, const std::string& per_page);

// The page's part of RunView: {number, per_page, matched (null when a scene
// filter leaves it unknown), has_next, states, scene}.
nlohmann::json JobPageJson(const JobPageQuery& q, const nlohmann::json& matched, bool has_next);

// The query that JobPageJson described.
JobPageQuery JobPageQueryOf(const nlohmann::json& page);

// The run page's filter form and the links to the previous and next pages.
std::string RenderJobPageControls(const std::string& run, const nlohmann::json& run_view);

}  // namespace fleetcal::scheduler::web
