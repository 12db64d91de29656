// The field checks the message schemas are written in (protocol.cc's
// validation and each message struct's Decode): a JSON object's fields by name
// and kind, with errors that name the message and the field.
#pragma once

#include <cstddef>
#include <cstdint>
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

// Each element of obj[name] (an array, when present) must be an object passing
// `check(fields, element, where)`; `first_index` numbers the elements in errors
// (a request sent in parts counts from where its part starts).
template <typename F>
Status EachObject(const nlohmann::json& obj, const char* name, const std::string& where, F check,
                  int64_t first_index = 0) {
  auto it = obj.find(name);
  if (it == obj.end()) return Status::Ok();
  for (size_t i = 0; i < it->size(); ++i) {
    const nlohmann::json& e = (*it)[i];
    std::string w = where + "." + name + "[" + std::to_string(first_index + static_cast<int64_t>(i)) + "]";
    if (!e.is_object()) return InvalidArgument(w + ": must be an object");
    RETURN_IF_ERROR(check(Fields(e, w), e, w));
  }
  return Status::Ok();
}

// A SHA-256 as the store keeps it: 64 lower-case hex digits.
inline bool IsHex64(const std::string& s) {
  if (s.size() != 64) return false;
  for (char c : s) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

// What a message struct's Decode checks first: `m` is a `type` message with
// an object body (the codec checked both already; a direct caller may not have).
inline Status ExpectMessage(const Message& m, Type type) {
  const std::string where = TypeName(type);
  if (m.type != type) return InvalidArgument(where + ": got a " + TypeName(m.type));
  if (!m.body.is_object()) return InvalidArgument(where + ": body must be a JSON object");
  return Status::Ok();
}

inline Status ExpectFrames(const Message& m, size_t lo, size_t hi, const std::string& where) {
  if (m.frames.size() < lo || m.frames.size() > hi) {
    return InvalidArgument(where + ": unexpected number of binary frames (" +
                           std::to_string(m.frames.size()) + ")");
  }
  return Status::Ok();
}

}  // namespace fleetcal::protocol::fields
