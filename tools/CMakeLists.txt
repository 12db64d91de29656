# Two executables, one command line. `fleetcal` (main.cc and the torch-free
# cmd_*.cc) runs the scheduler and the client subcommands without libtorch,
# and hands every other subcommand to `fleetcal-torch` (every cmd_*.cc) by
# exec with the same arguments (forward_to_torch.cc); its help lists both.
# A subcommand needs torch when its file includes torch or jobs/ headers other
# than the torch-free run config. Each cmd_*.cc registers itself.
file(GLOB FLEETCAL_CMD_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cc)
set(FLEETCAL_FRONT_CMD_SOURCES)
foreach(src ${FLEETCAL_CMD_SOURCES})
  file(STRINGS ${src} torch_includes REGEX "#include [<\"](torch/|jobs/)")
  list(FILTER torch_includes EXCLUDE REGEX "jobs/run_config.h")
  if(NOT torch_includes)
    list(APPEND FLEETCAL_FRONT_CMD_SOURCES ${src})
  endif()
endforeach()

# The torch-free part, compiled once for both executables.
add_library(fleetcal_cli_common OBJECT main.cc run_client.cc local_cluster.cc
            ${FLEETCAL_FRONT_CMD_SOURCES})
target_link_libraries(fleetcal_cli_common PUBLIC fleetcal_common CLI11::CLI11 fleetcal_jobs_config
                      fleetcal_storage fleetcal_scheduler fleetcal_worker fleetcal_tools_report)
# bench scale reads the scheduler's web page.
target_link_libraries(fleetcal_cli_common PRIVATE PkgConfig::HTTPLIB)

# The build id workers tell in HELLO (and `fleetcal --version` prints):
# version and commit, regenerated at every build, recompiled when it changes.
set(FLEETCAL_BUILD_INFO ${CMAKE_CURRENT_BINARY_DIR}/build_info.cc)
add_custom_target(fleetcal_build_info
  COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_SOURCE_DIR} -DOUT=${FLEETCAL_BUILD_INFO}
          -DVERSION=${FLEETCAL_VERSION} -P ${CMAKE_SOURCE_DIR}/cmake/build_info.cmake
  BYPRODUCTS ${FLEETCAL_BUILD_INFO}
  COMMENT "fleetcal build id")
set_source_files_properties(${FLEETCAL_BUILD_INFO} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

if(FLEETCAL_WITH_TORCH)
  set(FLEETCAL_TORCH_CMD_SOURCES ${FLEETCAL_CMD_SOURCES})
  list(REMOVE_ITEM FLEETCAL_TORCH_CMD_SOURCES ${FLEETCAL_FRONT_CMD_SOURCES})
  add_executable(fleetcal-torch ${FLEETCAL_TORCH_CMD_SOURCES} pretrain_checkpoint.cc forward_none.cc
                 ${FLEETCAL_BUILD_INFO})
  set_target_properties(fleetcal-torch PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
  target_link_libraries(fleetcal-torch PRIVATE fleetcal_cli_common fleetcal_jobs)
  fleetcal_use_torch(fleetcal-torch)
  add_dependencies(fleetcal-torch fleetcal_build_info)
  # Only the subcommands that include torch headers pay for the torch PCH.
  foreach(src ${FLEETCAL_TORCH_CMD_SOURCES})
    file(STRINGS ${src} torch_includes REGEX "#include [<\"](torch/|jobs/model/|jobs/train/|jobs/handlers/pipeline)")
    if(NOT torch_includes)
      set_source_files_properties(${src} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
    endif()
  endforeach()
  set_source_files_properties(forward_none.cc PROPERTIES SKIP_PRECOMPILE_HEADERS ON)

  # The names and help of fleetcal-torch's subcommands, for the front's help
  # and forwarding: written by that binary, so they cannot drift from it.
  set(FLEETCAL_TORCH_TABLE ${CMAKE_CURRENT_BINARY_DIR}/torch_commands.cc)
  add_custom_command(OUTPUT ${FLEETCAL_TORCH_TABLE}
    COMMAND $<TARGET_FILE:fleetcal-torch> --write-command-table ${FLEETCAL_TORCH_TABLE}
    DEPENDS fleetcal-torch
    COMMENT "fleetcal-torch's subcommand table")
else()
  # No fleetcal-torch: the front binary's table of torch subcommands is empty,
  # so it offers the scheduler and client subcommands only.
  set(FLEETCAL_TORCH_TABLE ${CMAKE_CURRENT_BINARY_DIR}/torch_commands.cc)
  file(WRITE ${FLEETCAL_TORCH_TABLE}
    "// Written by CMake for a build without torch (FLEETCAL_WITH_TORCH=OFF).\n"
    "#include \"tools/forwarded_commands.h\"\n"
    "namespace fleetcal::tools {\n"
    "const std::vector<ForwardedCommand>& TorchCommands() {\n"
    "  static const std::vector<ForwardedCommand> table;\n"
    "  return table;\n"
    "}\n"
    "}  // namespace fleetcal::tools\n")
endif()
add_executable(fleetcal forward_to_torch.cc ${FLEETCAL_TORCH_TABLE} ${FLEETCAL_BUILD_INFO})
set_target_properties(fleetcal PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(fleetcal PRIVATE fleetcal_cli_common)
add_dependencies(fleetcal fleetcal_build_info)

install(TARGETS fleetcal RUNTIME DESTINATION bin)
if(FLEETCAL_WITH_TORCH)
  add_dependencies(fleetcal fleetcal-torch)
  install(TARGETS fleetcal-torch RUNTIME DESTINATION libexec/fleetcal)
endif()

# `fleetcal` links no libtorch, and a torch subcommand still runs through it
# (without torch: the scheduler and client subcommands are there, no other).
add_test(NAME fleetcal_front_without_torch
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/front_binary_test.sh $<TARGET_FILE:fleetcal>
                 $<IF:$<BOOL:${FLEETCAL_WITH_TORCH}>,with-torch,without-torch>)

# Pieces of subcommands that are tested on their own.
add_library(fleetcal_tools_report STATIC nightly_report.cc nightly_promotion.cc run_comparison.cc)
target_link_libraries(fleetcal_tools_report PUBLIC fleetcal_common fleetcal_web_render)
fleetcal_add_test(nightly_report_test SOURCES nightly_report_test.cc LIBS fleetcal_tools_report)
# The training and probe pairs of `pretrain` and `probe`.
if(FLEETCAL_WITH_TORCH)
  add_library(fleetcal_tools_pairs STATIC pretrain_pairs.cc pair_distance.cc)
  target_link_libraries(fleetcal_tools_pairs PUBLIC fleetcal_common fleetcal_jobs)
  fleetcal_reuse_torch_pch(fleetcal_tools_pairs)
  target_link_libraries(fleetcal-torch PRIVATE fleetcal_tools_pairs)
  fleetcal_add_test(pretrain_pairs_test SOURCES pretrain_pairs_test.cc LIBS fleetcal_tools_pairs)
  fleetcal_reuse_torch_pch(pretrain_pairs_test)
  fleetcal_add_test(pair_distance_test SOURCES pair_distance_test.cc LIBS fleetcal_tools_pairs)
endif()

# The scheduler's memory stays bounded under many large uploads at once.
add_test(NAME bench_memory_bounded
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_memory_test.sh ${CMAKE_BINARY_DIR})
set_tests_properties(bench_memory_bounded PROPERTIES TIMEOUT 600)
if(FLEETCAL_SANITIZE)
  # ASan keeps freed memory in a 256 MB quarantine, which would read as the
  # scheduler holding uploads; a small one keeps the measurement honest.
  set_tests_properties(bench_memory_bounded PROPERTIES ENVIRONMENT "ASAN_OPTIONS=quarantine_size_mb=16")
endif()

# `fleetcal submit` of a 20,001-segment list (in parts) over real processes.
add_test(NAME submit_large_list
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/submit_large_list_test.sh $<TARGET_FILE:fleetcal>)
set_tests_properties(submit_large_list PROPERTIES TIMEOUT 300)
