#include "tests/testdata.h"

namespace fleetcal::testdata {

// FLEETCAL_TESTDATA_DIR is defined for this file alone (tests/CMakeLists.txt):
// a test's own translation units carry no source-tree path, so their compiled
// objects are the same for every checkout and are shared through ccache.
std::string Dust3rReferenceDir() { return FLEETCAL_TESTDATA_DIR "/dust3r/"; }

}  // namespace fleetcal::testdata
