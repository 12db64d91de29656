// The segment list a user submits (DESIGN.md): one segment per line, `PATH` or
// `SCENE_ID<TAB>PATH`; `#` starts a comment; blank lines are skipped. A bad line
// is reported with its line number, and nothing of the list is used.
#pragma once

#include <string>
#include <vector>

#include "common/status.h"

namespace fleetcal {

struct SegmentEntry {
  std::string scene;  // given, or the last component of the path
  std::string path;
  int line = 0;       // 1-based line in the list
};

// `base_dir`: relative paths are resolved against it (the list's folder) so a
// list means the same thing whichever folder submit runs in. Empty: kept as is.
StatusOr<std::vector<SegmentEntry>> ParseSegmentList(const std::string& text,
                                                     const std::string& base_dir = "");
// Reads `path` and parses it with the list's folder as base.
StatusOr<std::vector<SegmentEntry>> ReadSegmentList(const std::string& path);

}  // namespace fleetcal
