#include "scheduler/job_page.h"

#include <cctype>
#include <cstdio>

#include "scheduler/html_text.h"

namespace fleetcal::scheduler::web {

using nlohmann::json;

namespace {

// Percent-encoding of a query parameter's value (scene ids are free text).
std::string EncodeQueryValue(const std::string& s) {
  std::string out;
  for (unsigned char c : s) {
    if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~') {
      out += static_cast<char>(c);
    } else {
      char buf[4];
      std::snprintf(buf, sizeof(buf), "%%%02X", c);
      out += buf;
    }
  }
  return out;
}

StatusOr<int64_t> PositiveParam(const std::string& name, const std::string& text, int64_t max) {
  const int64_t n = ParseWholeNumber(text).value_or(0);
  if (n < 1 || n > max) {
    return InvalidArgument("'" + name + "' must be a whole number from 1 to " +
                           std::to_string(max) + ", not '" + text + "'");
  }
  return n;
}

std::string StatesParam(const storage::JobFilter& f) {
  std::string out;
  for (storage::JobState s : f.states) out += (out.empty() ? "" : ",") + std::string(storage::JobStateName(s));
  return out;
}

}  // namespace

StatusOr<storage::JobState> ParseStateParam(const std::string& param, const std::string& name) {
  auto s = storage::ParseJobState(name);
  if (s.ok()) return s;
  return InvalidArgument("'" + param + "': '" + name +
                         "' is not a job state (pending, queued, running, succeeded, failed, cancelled)");
}

std::optional<int64_t> ParseWholeNumber(const std::string& text) {
  try {
    size_t used = 0;
    const int64_t n = std::stoll(text, &used);
    if (used == text.size()) return n;
  } catch (const std::exception&) {
  }
  return std::nullopt;
}

StatusOr<JobPageQuery> ParseJobPageQuery(const std::string& state, const std::string& scene,
                                         const std::string& page, const std::string& per_page) {
  JobPageQuery q;
  size_t start = 0;
  while (start < state.size()) {
    size_t comma = state.find(',', start);
    if (comma == std::string::npos) comma = state.size();
    ASSIGN_OR_RETURN(storage::JobState s, ParseStateParam("state", state.substr(start, comma - start)));
    q.filter.states.push_back(s);
    start = comma + 1;
  }
  q.filter.scene = scene;
  if (!page.empty()) {
    ASSIGN_OR_RETURN(q.page, PositiveParam("page", page, int64_t{1} << 40));
  }
  if (!per_page.empty()) {
    ASSIGN_OR_RETURN(q.per_page, PositiveParam("per_page", per_page, kMaxJobsPerPage));
  }
  return q;
}

std::string JobPageQuery::QueryString(int64_t n) const {
  std::string q;
  auto add = [&](const std::string& key, const std::string& value) {
    q += (q.empty() ? "?" : "&") + key + "=" + EncodeQueryValue(value);
  };
  if (!filter.states.empty()) add("state", StatesParam(filter));
  if (!filter.scene.empty()) add("scene", filter.scene);
  if (per_page != kJobsPerPage) add("per_page", std::to_string(per_page));
  if (n != 1) add("page", std::to_string(n));
  return q;
}

json JobPageJson(const JobPageQuery& q, const json& matched, bool has_next) {
  json states = json::array();
  for (storage::JobState s : q.filter.states) states.push_back(storage::JobStateName(s));
  return {{"number", q.page}, {"per_page", q.per_page}, {"matched", matched},
          {"has_next", has_next}, {"states", states}, {"scene", q.filter.scene}};
}

JobPageQuery JobPageQueryOf(const json& p) {
  JobPageQuery q;
  for (const auto& s : p.value("states", json::array())) {
    if (auto state = storage::ParseJobState(s.get<std::string>()); state.ok()) q.filter.states.push_back(*state);
  }
  q.filter.scene = p.value("scene", "");
  q.page = p.value("number", int64_t{1});
  q.per_page = p.value("per_page", kJobsPerPage);
  return q;
}

std::string RenderJobPageControls(const std::string& run, const json& view) {
  const json& p = view["page"];
  const JobPageQuery q = JobPageQueryOf(p);
  const std::string base = "/runs/" + EscapeHtml(run);
  const std::string chosen = StatesParam(q.filter);
  std::string h = "<form id=\"job-filter\" method=\"get\" action=\"" + base +
                  "\">state <select name=\"state\"><option value=\"\">any</option>";
  for (int i = 0; i < 6; ++i) {  // every storage::JobState
    const std::string s = storage::JobStateName(static_cast<storage::JobState>(i));
    h += std::string("<option") + (chosen == s ? " selected" : "") + ">" + s + "</option>";
  }
  h += "</select> scene <input name=\"scene\" value=\"" + EscapeHtml(q.filter.scene) +
       "\"> <button>show</button></form>";
  const int64_t first = (q.page - 1) * q.per_page;
  const int64_t shown = static_cast<int64_t>(view["jobs"].size());
  h += "<p id=\"job-pager\">";
  if (shown == 0) {
    h += "no jobs on this page";
  } else {
    h += "jobs " + std::to_string(first + 1) + "&ndash;" + std::to_string(first + shown);
  }
  if (p["matched"].is_number()) h += " of " + std::to_string(p["matched"].get<int64_t>());
  if (q.page > 1) {
    h += " &middot; <a id=\"prev-page\" href=\"" + base + EscapeHtml(q.QueryString(q.page - 1)) +
         "\">previous</a>";
  }
  if (p.value("has_next", false)) {
    h += " &middot; <a id=\"next-page\" href=\"" + base + EscapeHtml(q.QueryString(q.page + 1)) +
         "\">next</a>";
  }
  return h + "</p>";
}

}  // namespace fleetcal::scheduler::web
