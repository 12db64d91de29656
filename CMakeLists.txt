cmake_minimum_required(VERSION 3.18)
project(fleetcal VERSION 0.1.0 LANGUAGES CXX)
set(FLEETCAL_VERSION ${PROJECT_VERSION})

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
# RelWithDebInfo with -O2 and light debug info: tests run fast and stack traces stay readable.
set(CMAKE_CXX_FLAGS_RELWITHDEBINFO "-O2 -g1 -DNDEBUG")

option(FLEETCAL_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
if(FLEETCAL_SANITIZE)
  # A UBSan report aborts (it would otherwise print and carry on, and the
  # test would pass).
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# Real libFuzzer harnesses (clang only; scripts/fuzz.sh). Everything is built
# with coverage instrumentation and ASan/UBSan so a fuzzer sees the bugs.
option(FLEETCAL_FUZZ "Build fuzz/ as libFuzzer binaries (clang)" OFF)
if(FLEETCAL_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(cppzmq REQUIRED)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(GTest REQUIRED)
# OFF: the scheduler, the store, the client library and the front binary
# `fleetcal` (scheduler and client subcommands) only, without libtorch,
# OpenCV, Ceres or protobuf: what a scheduler image needs. The torch
# subcommands (worker, demo, study, ...) and jobs/ beyond the run config are
# then not built.
option(FLEETCAL_WITH_TORCH "Build jobs/, the worker's handlers and fleetcal-torch (needs libtorch)" ON)
if(FLEETCAL_WITH_TORCH)
  # Torch is found by FLEETCAL_TORCH_DIR / Torch_DIR on GPU hosts (CUDA libtorch 2.x), else Debian's.
  find_package(Torch REQUIRED)
  find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
  find_package(Ceres REQUIRED)
endif()

include(CTest)
include(cmake/fleetcal.cmake)

include_directories(${CMAKE_SOURCE_DIR})

add_subdirectory(common)
add_subdirectory(storage)
add_subdirectory(jobs)
add_subdirectory(scheduler)
add_subdirectory(worker)
add_subdirectory(tools)
add_subdirectory(tests)
add_subdirectory(fuzz)
add_subdirectory(deploy)
