// Text helpers of every HTML fleetcal renders (the scheduler's pages and the
// nightly report): escaping, and numbers and JSON values as text.
#pragma once

#include <string>

#include <nlohmann/json.hpp>

namespace fleetcal::scheduler::web {

// Text made safe inside HTML elements and attributes.
std::string EscapeHtml(const std::string& s);
std::string Str(const nlohmann::json& v);       // a string as is, null as "", else JSON
std::string Fmt(const char* format, double v);  // printf of one number

}  // namespace fleetcal::scheduler::web
