// The sample configs of deploy/config parse with the project's own parsers
// (the strict run config and the segment list), so a sample never drifts
// from what `fleetcal submit` and `fleetcal nightly` accept.
#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <set>
#include <sstream>

#include "common/segment_list.h"
#include "jobs/run_config.h"

namespace fleetcal {
namespace {

TEST(DeployConfigTest, SampleRunConfigIsAValidRunConfig) {
  auto config = jobs::RunConfig::FromFile("deploy/config/run.json");
  ASSERT_TRUE(config.ok()) << config.status();
  // The sample spells out the paper's defaults (DESIGN.md "The method").
  EXPECT_EQ(config->calib_images, 10);
  EXPECT_EQ(config->align.iterations, 200);
  EXPECT_EQ(config->lora.rank, 16);
  EXPECT_EQ(config->train.epochs, 10);
  EXPECT_TRUE(config->Check().ok());
}

TEST(DeployConfigTest, SampleSuiteIsAValidSegmentList) {
  auto entries = ReadSegmentList("deploy/config/suite.txt");
  ASSERT_TRUE(entries.ok()) << entries.status();
  ASSERT_GE(entries->size(), 4u);
  std::set<std::string> scenes;
  for (const auto& e : *entries) {
    EXPECT_FALSE(e.path.empty());
    EXPECT_TRUE(scenes.insert(e.scene).second) << "scene " << e.scene << " twice";
  }
  EXPECT_EQ((*entries)[0].scene, "day-000");
}

TEST(DeployConfigTest, SampleEnvironmentFileHasOnlyAssignments) {
  std::ifstream in("deploy/config/fleetcal.env");
  ASSERT_TRUE(in) << "deploy/config/fleetcal.env is missing";
  // systemd's EnvironmentFile= format as used here: KEY=VALUE, # comments.
  std::regex assignment("[A-Z_][A-Z0-9_]*=[^\"'`$]*");
  std::string line;
  int number = 0, assignments = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.empty() || line[0] == '#') continue;
    EXPECT_TRUE(std::regex_match(line, assignment)) << "fleetcal.env:" << number << ": " << line;
    ++assignments;
  }
  EXPECT_GT(assignments, 5);
}

}  // namespace
}  // namespace fleetcal
