// The tiny reference model (config A of the golden files: 64x64, 2 encoder
// and 2 decoder blocks) with its reference weights, for the training tests.
#pragma once

#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "jobs/model/dust3r.h"
#include "tests/testdata.h"

namespace fleetcal::train::testing {

inline std::shared_ptr<model::Dust3rImpl> ReferenceModelA() {
  const std::string ref = testdata::Dust3rReferenceDir();
  auto c = model::Dust3rConfig::FromJsonFile(ref + "A_config.json");
  EXPECT_TRUE(c.ok());
  auto m = std::make_shared<model::Dust3rImpl>(*c);
  EXPECT_TRUE(model::LoadCheckpoint(*m, ref + "A_weights.safetensors").ok());
  return m;
}

}  // namespace fleetcal::train::testing
