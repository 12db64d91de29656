// Where tests find the data checked in under testdata/. The path is absolute
// and fixed when CMake configures the build, so a test binary finds the data
// from any working directory (ctest's, a debugger's, a shell in build/).
#pragma once

#include <string>

namespace fleetcal::testdata {

// testdata/dust3r/ of the source tree, with a trailing slash: data made with
// the official DUSt3R code (testdata/dust3r/README.md says what each file is).
std::string Dust3rReferenceDir();

}  // namespace fleetcal::testdata
