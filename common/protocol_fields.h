// The field checks the message schemas are written in (protocol.cc's
// validation and each message struct's Decode): a JSON object's fields by name
// and kind, with errors that name the message and the field.
#pragma once

#include <cstddef>
#include <string>

#include <nlohmann/json.hpp>

#include "common/protocol.h"
#include "common/status.h"

namespace fleetcal::protocol::fields {

enum class Kind { kString, kInt, kNumber, kBool, kObject, kArray };

inline const char* KindName(Kind k) {
  switch (k) {
    case Kind::kString: return "a string";
    case Kind::kInt: return "an integer";
    case Kind::kNumber: return "a number";
    case Kind::kBool: return "a boolean";
    case Kind::kObject: return "an object";
    case Kind::kArray: return "an array";
  }
  return "?";
}

inline bool IsKind(const nlohmann::json& v, Kind k) {
  switch (k) {
    case Kind::kString: return v.is_string();
    case Kind::kInt: return v.is_number_integer();
    case Kind::kNumber: return v.is_number();
    case Kind::kBool: return v.is_boolean();
    case Kind::kObject: return v.is_object();
    case Kind::kArray: return v.is_array();
  }
  return false;
}

// Field checks on one JSON object; `where` names it in the message.
class Fields {
 public:
  Fields(const nlohmann::json& obj, std::string where) : obj_(obj), where_(std::move(where)) {}
  Status Need(const char* name, Kind kind) const { return Check(name, kind, true); }
  Status May(const char* name, Kind kind) const { return Check(name, kind, false); }
  Status NonNegative(const char* name) const {
    auto it = obj_.find(name);
    if (it != obj_.end() && it->is_number() && it->get<double>() < 0) {
      return InvalidArgument(where_ + ": field '" + name + "' must not be negative");
    }
    return Status::Ok();
  }
  Status Strings(const char* name, bool required) const {
    RETURN_IF_ERROR(Check(name, Kind::kArray, required));
    auto it = obj_.find(name);
    if (it == obj_.end()) return Status::Ok();
    for (const auto& s : *it) {
      if (!s.is_string()) {
        return InvalidArgument(where_ + ": field '" + name + "' must hold only strings");
      }
    }
    return Status::Ok();
  }

 private:
  Status Check(const char* name, Kind kind, bool required) const {
    auto it = obj_.find(name);
    if (it == obj_.end()) {
      if (!required) return Status::Ok();
      return InvalidArgument(where_ + ": missing field '" + name + "'");
    }
    if (!IsKind(*it, kind)) {
      return InvalidArgument(where_ + ": field '" + name + "' must be " + KindName(kind));
    }
    return Status::Ok();
  }
  const nlohmann::json& obj_;
  std::string where_;
};


inline Status ExpectFrames(const Message& m, size_t lo, size_t hi, const std::string& where) {
  if (m.frames.size() < lo || m.frames.size() > hi) {
    return InvalidArgument(where + ": unexpected number of binary frames (" +
                           std::to_string(m.frames.size()) + ")");
  }
  return Status::Ok();
}

}  // namespace fleetcal::protocol::fields
