// Small file helpers that return Status instead of throwing.
#pragma once

#include <string>

#include "common/status.h"

namespace fleetcal {

StatusOr<std::string> ReadFile(const std::string& path);
// Durable write: `path.tmp-XXXX` in the same folder, fsync the file, rename over
// `path`, fsync the folder. Readers see the old bytes or the new, never a mix.
Status WriteFileAtomic(const std::string& path, const std::string& bytes);
Status MakeDirs(const std::string& path);
bool FileExists(const std::string& path);

}  // namespace fleetcal
