#include "common/segment_list.h"

#include <filesystem>
#include <set>

#include "common/fs.h"

namespace fleetcal {
namespace {

std::string Trim(const std::string& s) {
  size_t b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  size_t e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

// Scene ids become file names and job ids: keep them to a safe alphabet.
bool ValidSceneId(const std::string& id) {
  if (id.empty() || id.size() > 200 || id == "." || id == "..") return false;
  for (char c : id) {
    bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
              c == '-' || c == '_' || c == '.';
    if (!ok) return false;
  }
  return true;
}

}  // namespace

StatusOr<std::vector<SegmentEntry>> ParseSegmentList(const std::string& text,
                                                     const std::string& base_dir) {
  std::vector<SegmentEntry> out;
  std::set<std::string> seen;
  size_t pos = 0;
  int line_no = 0;
  while (pos <= text.size()) {
    size_t nl = text.find('\n', pos);
    std::string raw = text.substr(pos, nl == std::string::npos ? std::string::npos : nl - pos);
    pos = nl == std::string::npos ? text.size() + 1 : nl + 1;
    ++line_no;
    std::string where = "segment list line " + std::to_string(line_no);
    if (raw.find('\0') != std::string::npos) return InvalidArgument(where + ": NUL byte");
    size_t hash = raw.find('#');
    std::string line = hash == std::string::npos ? raw : raw.substr(0, hash);
    if (Trim(line).empty()) continue;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    SegmentEntry e;
    e.line = line_no;
    size_t tab = line.find('\t');
    if (tab != std::string::npos) {
      e.scene = Trim(line.substr(0, tab));
      e.path = Trim(line.substr(tab + 1));
      if (e.path.find('\t') != std::string::npos) {
        return InvalidArgument(where + ": more than one tab; expected SCENE_ID<TAB>PATH");
      }
      if (e.scene.empty()) return InvalidArgument(where + ": empty scene id before the tab");
      if (e.path.empty()) return InvalidArgument(where + ": empty path after the tab");
    } else {
      e.path = Trim(line);
    }
    std::filesystem::path p(e.path);
    if (!base_dir.empty() && p.is_relative()) p = std::filesystem::path(base_dir) / p;
    p = p.lexically_normal();
    if (p.filename().empty()) p = p.parent_path();  // "seg/" -> "seg"
    e.path = p.string();
    if (e.scene.empty()) e.scene = p.filename().string();
    if (!ValidSceneId(e.scene)) {
      return InvalidArgument(where + ": scene id '" + e.scene +
                             "' may hold only letters, digits, '-', '_' and '.'");
    }
    if (!seen.insert(e.scene).second) {
      return InvalidArgument(where + ": scene id '" + e.scene + "' appears twice");
    }
    out.push_back(std::move(e));
  }
  if (out.empty()) return InvalidArgument("segment list has no segments");
  return out;
}

StatusOr<std::vector<SegmentEntry>> ReadSegmentList(const std::string& path) {
  ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  std::string base = std::filesystem::path(path).parent_path().string();
  if (base.empty()) base = ".";
  auto parsed = ParseSegmentList(text, std::filesystem::absolute(base).string());
  if (!parsed.ok()) return parsed.status().WithContext(path);
  return parsed;
}

}  // namespace fleetcal
