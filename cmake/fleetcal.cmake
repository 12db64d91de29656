# fleetcal_add_test(NAME SOURCES a_test.cc ... LIBS lib ... [LABELS l ...])
# One gtest executable per folder; ctest discovers each TEST as its own case.
# Every test links fleetcal_testdata (tests/testdata.h: where testdata/ is).
include(GoogleTest)
function(fleetcal_add_test name)
  cmake_parse_arguments(T "" "TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_LIBS} fleetcal_testdata GTest::gtest GTest::gtest_main Threads::Threads)
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 600)
  endif()
  gtest_discover_tests(${name}
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
    PROPERTIES TIMEOUT ${T_TIMEOUT} LABELS "${T_LABELS}"
    DISCOVERY_TIMEOUT 60)
endfunction()

# Targets that include <torch/torch.h> get it precompiled: a plain TU costs ~17 s.
# fleetcal_use_torch(target [PUBLIC]): PUBLIC when the target's headers show torch types.
function(fleetcal_use_torch target)
  set(scope PRIVATE)
  if(ARGC GREATER 1)
    set(scope ${ARGV1})
  endif()
  target_link_libraries(${target} ${scope} ${TORCH_LIBRARIES})
  target_include_directories(${target} SYSTEM ${scope} ${TORCH_INCLUDE_DIRS})
  separate_arguments(torch_flags UNIX_COMMAND "${TORCH_CXX_FLAGS}")
  target_compile_options(${target} ${scope} ${torch_flags})
  target_precompile_headers(${target} PRIVATE <torch/torch.h>)
endfunction()

# fleetcal_reuse_torch_pch(target): the torch PCH of fleetcal_jobs_model for
# another target. A PCH is only used with the flags it was built with: the
# library's is -fPIC, while CMake builds executables -fPIE, so an executable
# would silently ignore it ("created and used with different settings of
# -fpie") and compile torch.h in every TU. Executables here compile -fPIC too
# (they still link as position-independent executables).
function(fleetcal_reuse_torch_pch target)
  target_precompile_headers(${target} REUSE_FROM fleetcal_jobs_model)
  get_target_property(type ${target} TYPE)
  if(type STREQUAL "EXECUTABLE")
    set_target_properties(${target} PROPERTIES POSITION_INDEPENDENT_CODE OFF)
    target_compile_options(${target} PRIVATE -fPIC)
  endif()
endfunction()
