// Helpers shared by the jobs/data tests: a fresh temporary folder per test.
#pragma once

#include <filesystem>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>

namespace fleetcal::data::testing {

inline std::string TempDir(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::filesystem::path p = std::filesystem::temp_directory_path() /
                            ("fleetcal_data_" + std::string(info->test_suite_name()) + "_" +
                             info->name() + "_" + std::to_string(::getpid())) / name;
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p.string();
}

}  // namespace fleetcal::data::testing
