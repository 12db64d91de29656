# libFuzzer harnesses. With -DFLEETCAL_FUZZ=ON (clang) they are real fuzzers
# (scripts/fuzz.sh runs them); in the normal build each is a replay program that
# ctest runs over the kept corpus, so what a fuzzer once found stays fixed.
function(fleetcal_add_fuzzer name)
  cmake_parse_arguments(F "" "" "SOURCES;LIBS" ${ARGN})
  if(FLEETCAL_FUZZ)
    add_executable(${name} ${F_SOURCES})
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(${name} ${F_SOURCES} replay_main.cc)
    add_test(NAME ${name}_corpus COMMAND ${name} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    set_tests_properties(${name}_corpus PROPERTIES TIMEOUT 300 LABELS fuzz)
  endif()
  target_link_libraries(${name} PRIVATE ${F_LIBS})
  list(APPEND FLEETCAL_FUZZERS ${name})
  set(FLEETCAL_FUZZERS ${FLEETCAL_FUZZERS} PARENT_SCOPE)
endfunction()

fleetcal_add_fuzzer(safetensors_fuzz SOURCES safetensors_fuzz.cc LIBS fleetcal_common)
fleetcal_add_fuzzer(run_config_fuzz SOURCES run_config_fuzz.cc LIBS fleetcal_jobs_config)
fleetcal_add_fuzzer(protocol_fuzz SOURCES protocol_fuzz.cc LIBS fleetcal_common)
fleetcal_add_fuzzer(segment_list_fuzz SOURCES segment_list_fuzz.cc LIBS fleetcal_common)
# The reader alone (not all of fleetcal_jobs_data, which pulls in OpenCV);
# its protobuf classes come with jobs/data (not built without torch).
if(TARGET fleetcal_waymo_proto)
  fleetcal_add_fuzzer(tfrecord_fuzz SOURCES tfrecord_fuzz.cc ${CMAKE_SOURCE_DIR}/jobs/data/tfrecord.cc
    LIBS fleetcal_common fleetcal_waymo_proto)
endif()

add_custom_target(fuzzers DEPENDS ${FLEETCAL_FUZZERS})

# A short real fuzzing pass in the test suite (clang builds its own tree in build-fuzz/).
find_program(CLANGXX14 clang++-14)
if(NOT FLEETCAL_FUZZ AND CLANGXX14)
  add_test(NAME fuzz_short COMMAND bash scripts/fuzz.sh 20000 WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  # FUZZ_MERGE=0: what the short pass finds stays in build-fuzz/work, not in
  # the kept corpus of the source tree.
  set_tests_properties(fuzz_short PROPERTIES TIMEOUT 900 LABELS fuzz RUN_SERIAL TRUE
                       ENVIRONMENT FUZZ_MERGE=0)
endif()
