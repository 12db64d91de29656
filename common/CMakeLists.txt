add_library(fleetcal_common STATIC
  status.cc
  safetensors.cc
  sha256.cc
  fs.cc
  logging.cc
  ids.cc
)
target_link_libraries(fleetcal_common
  PUBLIC nlohmann_json::nlohmann_json spdlog::spdlog Eigen3::Eigen Threads::Threads
  PRIVATE OpenSSL::Crypto)

fleetcal_add_test(common_test
  SOURCES status_test.cc safetensors_test.cc sha256_test.cc
  LIBS fleetcal_common)
