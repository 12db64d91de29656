# The fleetcal executable: main.cc plus every cmd_*.cc (each registers itself).
file(GLOB FLEETCAL_CMD_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cc)
add_executable(fleetcal main.cc ${FLEETCAL_CMD_SOURCES})
set_target_properties(fleetcal PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(fleetcal PRIVATE fleetcal_common CLI11::CLI11 fleetcal_jobs)
foreach(lib fleetcal_storage fleetcal_scheduler fleetcal_worker)
  if(TARGET ${lib})
    target_link_libraries(fleetcal PRIVATE ${lib})
  endif()
endforeach()
fleetcal_use_torch(fleetcal)
# Only the subcommands that include torch headers pay for the torch PCH; the
# rest (client commands, scheduler, store) compile without it.
foreach(src ${FLEETCAL_CMD_SOURCES})
  file(STRINGS ${src} torch_includes REGEX "#include [<\"](torch/|jobs/model/|jobs/train/|jobs/handlers/pipeline)")
  if(NOT torch_includes)
    set_source_files_properties(${src} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  endif()
endforeach()
set_source_files_properties(main.cc run_client.cc local_cluster.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

# The build id workers tell in HELLO (and `fleetcal --version` prints):
# version and commit, regenerated at every build, recompiled when it changes.
set(FLEETCAL_BUILD_INFO ${CMAKE_CURRENT_BINARY_DIR}/build_info.cc)
add_custom_target(fleetcal_build_info
  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_SOURCE_DIR} -DOUT=${FLEETCAL_BUILD_INFO}
          -DVERSION=${FLEETCAL_VERSION} -P ${CMAKE_SOURCE_DIR}/cmake/build_info.cmake
  BYPRODUCTS ${FLEETCAL_BUILD_INFO}
  COMMENT "fleetcal build id")
target_sources(fleetcal PRIVATE ${FLEETCAL_BUILD_INFO})
set_source_files_properties(${FLEETCAL_BUILD_INFO} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
add_dependencies(fleetcal fleetcal_build_info)

# Pieces of subcommands that are tested on their own.
add_library(fleetcal_tools_report STATIC nightly_report.cc nightly_promotion.cc run_comparison.cc)
# Run-driving helpers of demo, nightly and artifacts.
target_sources(fleetcal PRIVATE run_client.cc local_cluster.cc)
target_link_libraries(fleetcal_tools_report PUBLIC fleetcal_common fleetcal_web_render)
target_link_libraries(fleetcal PRIVATE fleetcal_tools_report)
fleetcal_add_test(nightly_report_test SOURCES nightly_report_test.cc LIBS fleetcal_tools_report)
# The training and probe pairs of `pretrain` and `probe`.
add_library(fleetcal_tools_pairs STATIC pretrain_pairs.cc)
target_link_libraries(fleetcal_tools_pairs PUBLIC fleetcal_common fleetcal_jobs)
fleetcal_reuse_torch_pch(fleetcal_tools_pairs)
target_link_libraries(fleetcal PRIVATE fleetcal_tools_pairs)
fleetcal_add_test(pretrain_pairs_test SOURCES pretrain_pairs_test.cc LIBS fleetcal_tools_pairs)
fleetcal_reuse_torch_pch(pretrain_pairs_test)

# The scheduler's memory stays bounded under many large uploads at once.
add_test(NAME bench_memory_bounded
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_memory_test.sh ${CMAKE_BINARY_DIR})
set_tests_properties(bench_memory_bounded PROPERTIES TIMEOUT 600)
if(FLEETCAL_SANITIZE)
  # ASan keeps freed memory in a 256 MB quarantine, which would read as the
  # scheduler holding uploads; a small one keeps the measurement honest.
  set_tests_properties(bench_memory_bounded PROPERTIES ENVIRONMENT "ASAN_OPTIONS=quarantine_size_mb=16")
endif()
