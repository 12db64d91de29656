// Fixtures shared by the handler tests (handlers_test, bad_inputs_test): a
// per-process scratch root, small synthetic segments, a tiny model config.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "common/fs.h"
#include "jobs/data/synth.h"
#include "jobs/model/config.h"

namespace fleetcal::jobs::testutil {

// A fresh folder for one test suite in this process (ctest runs the cases of
// a suite in parallel processes), with the handlers' cache inside it.
inline std::string MakeSuiteRoot(const std::string& suite) {
  std::string root = testing::TempDir() + "/" + suite + "." + std::to_string(getpid());
  std::filesystem::remove_all(root);
  EXPECT_TRUE(MakeDirs(root).ok()) << root;
  setenv("FLEETCAL_CACHE_DIR", (root + "/cache").c_str(), 1);
  return root;
}

// Removes what MakeSuiteRoot made (from TearDownTestSuite), unless
// FLEETCAL_KEEP_TEST_DIRS is set for a look afterwards.
inline void RemoveSuiteRoot(const std::string& root) {
  if (root.empty() || std::getenv("FLEETCAL_KEEP_TEST_DIRS") != nullptr) return;
  std::error_code ec;
  std::filesystem::remove_all(root, ec);
}

// 40 frames of 64x48 without moving cars: enough for calibration's sampling.
inline data::SynthOptions SmallSynthOptions() {
  data::SynthOptions so;
  so.frames = 40;
  so.width = 64;
  so.height = 48;
  so.moving_cars = 0;
  return so;
}

// A tiny model of the official architecture (linear head) for 64 px inputs.
inline model::Dust3rConfig TinyModelConfig() {
  model::Dust3rConfig c;
  c.img_size_h = c.img_size_w = 64;
  c.enc_embed_dim = 32;
  c.enc_depth = 1;
  c.enc_num_heads = 2;
  c.dec_embed_dim = 32;
  c.dec_depth = 1;
  c.dec_num_heads = 2;
  return c;
}

}  // namespace fleetcal::jobs::testutil
