# integration tests and end-to-end scripts.

# Where tests find testdata/ (tests/testdata.h); fleetcal_add_test links it into
# every test.
add_library(fleetcal_testdata STATIC testdata.cc)
target_compile_definitions(fleetcal_testdata PRIVATE FLEETCAL_TESTDATA_DIR="${CMAKE_SOURCE_DIR}/testdata")

# A worker process with a test-only "sleep" kind (the product binary has none).
add_executable(fleetcal_test_worker test_worker_main.cc)
target_link_libraries(fleetcal_test_worker PRIVATE fleetcal_worker CLI11::CLI11)

# Scheduler + workers + CLI as real processes on loopback.
fleetcal_add_test(integration_test
  SOURCES integration_test.cc
  LIBS fleetcal_storage
  TIMEOUT 600)
target_compile_definitions(integration_test PRIVATE
  FLEETCAL_BIN="$<TARGET_FILE:fleetcal>"
  TEST_WORKER_BIN="$<TARGET_FILE:fleetcal_test_worker>")
add_dependencies(integration_test fleetcal fleetcal_test_worker)

# The web page (headless Chromium), /metrics and `fleetcal logs`.
if(TARGET fleetcal_jobs_eval)
  fleetcal_add_test(web_test
    SOURCES web_test.cc web_views_test.cc
    LIBS fleetcal_scheduler fleetcal_jobs_eval PkgConfig::HTTPLIB
    TIMEOUT 480)
  target_compile_definitions(web_test PRIVATE
    FLEETCAL_BIN="$<TARGET_FILE:fleetcal>"
    TEST_WORKER_BIN="$<TARGET_FILE:fleetcal_test_worker>")
  add_dependencies(web_test fleetcal fleetcal_test_worker)
endif()

if(FLEETCAL_WITH_TORCH)  # runs fleetcal-torch subcommands
# End to end: real calibrate and evaluate jobs over real processes.
add_test(NAME e2e_calibrate COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_calibrate.sh ${CMAKE_BINARY_DIR})
set_tests_properties(e2e_calibrate PROPERTIES TIMEOUT 900 LABELS e2e)
# Bad inputs end to end (corrupt, truncated, vanished segments) fail permanently, crash nothing, change nothing stored.
add_test(NAME e2e_bad_inputs COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_bad_inputs.sh ${CMAKE_BINARY_DIR})
set_tests_properties(e2e_bad_inputs PROPERTIES TIMEOUT 900 LABELS e2e)
endif()

if(FLEETCAL_WITH_TORCH)  # runs fleetcal-torch subcommands
# Graceful drain of workers and the scheduler (SIGTERM) over real processes.
fleetcal_add_test(drain_test
  SOURCES drain_test.cc
  LIBS fleetcal_scheduler fleetcal_storage
  TIMEOUT 300)
target_compile_definitions(drain_test PRIVATE
  FLEETCAL_BIN="$<TARGET_FILE:fleetcal>"
  TEST_WORKER_BIN="$<TARGET_FILE:fleetcal_test_worker>")
add_dependencies(drain_test fleetcal fleetcal_test_worker)
endif()

# `fleetcal chaos`, short: two trials of 200 jobs with SIGKILLed workers and scheduler.
add_test(NAME chaos_short COMMAND fleetcal --log-level warn chaos --trials 2 --seed 7)
set_tests_properties(chaos_short PROPERTIES TIMEOUT 600 LABELS chaos)

if(FLEETCAL_WITH_TORCH)  # runs fleetcal-torch subcommands
# `fleetcal keygen`, a scheduler with CURVE keys and client commands
# with and without them, idempotent `fleetcal submit`, over real processes.
fleetcal_add_test(curve_cli_test
  SOURCES curve_cli_test.cc
  LIBS fleetcal_storage
  TIMEOUT 300)
target_compile_definitions(curve_cli_test PRIVATE FLEETCAL_BIN="$<TARGET_FILE:fleetcal>")
add_dependencies(curve_cli_test fleetcal)
endif()

if(FLEETCAL_WITH_TORCH)  # runs fleetcal-torch subcommands
# Nightly: a clean rerun exits 0, a planted regression exits 1 and is named.
add_test(NAME e2e_nightly COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_nightly.sh ${CMAKE_BINARY_DIR})
set_tests_properties(e2e_nightly PROPERTIES TIMEOUT 600 LABELS e2e)
# Champion adapters through `fleetcal nightly --promote`, twice on one store.
add_test(NAME e2e_promote COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_promote.sh ${CMAKE_BINARY_DIR})
set_tests_properties(e2e_promote PROPERTIES TIMEOUT 600 LABELS e2e)
endif()

# A scheduler SIGKILLed inside a promotion's transaction leaves every
# old champion (all or nothing), over real processes.
fleetcal_add_test(promote_kill_test
  SOURCES promote_kill_test.cc
  LIBS fleetcal_scheduler fleetcal_storage
  TIMEOUT 300)
target_compile_definitions(promote_kill_test PRIVATE
  FLEETCAL_BIN="$<TARGET_FILE:fleetcal>"
  TEST_WORKER_BIN="$<TARGET_FILE:fleetcal_test_worker>")
add_dependencies(promote_kill_test fleetcal fleetcal_test_worker)

if(FLEETCAL_WITH_TORCH)  # runs fleetcal-torch subcommands
add_test(NAME e2e_study COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_study.sh ${CMAKE_BINARY_DIR})
set_tests_properties(e2e_study PROPERTIES TIMEOUT 600 LABELS e2e)

add_test(NAME e2e_pretrain COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_pretrain.sh ${CMAKE_BINARY_DIR})
set_tests_properties(e2e_pretrain PROPERTIES TIMEOUT 600 LABELS e2e)
add_test(NAME e2e_probe COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/e2e_probe.sh ${CMAKE_BINARY_DIR})
set_tests_properties(e2e_probe PROPERTIES TIMEOUT 600 LABELS e2e)
endif()

# A corrupt stored adapter, a full disk, a read-only store, over real processes.
fleetcal_add_test(store_faults_test
  SOURCES store_faults_test.cc
  LIBS fleetcal_scheduler fleetcal_storage
  TIMEOUT 300)
target_compile_definitions(store_faults_test PRIVATE
  FLEETCAL_BIN="$<TARGET_FILE:fleetcal>"
  TEST_WORKER_BIN="$<TARGET_FILE:fleetcal_test_worker>")
add_dependencies(store_faults_test fleetcal fleetcal_test_worker)

if(FLEETCAL_WITH_TORCH)  # runs fleetcal-torch subcommands
# `fleetcal bench model --json` covers config A and the tiny model at 1 and 2 threads.
add_test(NAME bench_model_check COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_model_check.sh ${CMAKE_BINARY_DIR})
set_tests_properties(bench_model_check PROPERTIES TIMEOUT 300)
endif()

# `fleetcal bench scheduler --json` prints exactly its three figures.
add_test(NAME bench_scheduler_check COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_scheduler_check.sh ${CMAKE_BINARY_DIR})
set_tests_properties(bench_scheduler_check PROPERTIES TIMEOUT 120)

# Issue 17: `fleetcal bench scale --json` prints every figure of a queued run
# (a run of 300 segments here; the benchmark's own size is --segments 100000).
add_test(NAME bench_scale_check COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/bench_scale_check.sh ${CMAKE_BINARY_DIR})
set_tests_properties(bench_scale_check PROPERTIES TIMEOUT 300)

# The fault-injecting TCP proxy the lossy-network tests put between workers
# and the scheduler (latency, jitter, bandwidth cap, resets, partitions).
add_library(fleetcal_fault_proxy STATIC fault_proxy.cc)
target_link_libraries(fleetcal_fault_proxy PUBLIC Threads::Threads)
fleetcal_add_test(fault_proxy_test
  SOURCES fault_proxy_test.cc
  LIBS fleetcal_fault_proxy
  TIMEOUT 120)
fleetcal_add_test(lossy_network_test
  SOURCES lossy_network_test.cc
  LIBS fleetcal_fault_proxy fleetcal_storage
  TIMEOUT 600)
target_compile_definitions(lossy_network_test PRIVATE
  FLEETCAL_BIN="$<TARGET_FILE:fleetcal>"
  TEST_WORKER_BIN="$<TARGET_FILE:fleetcal_test_worker>")
add_dependencies(lossy_network_test fleetcal fleetcal_test_worker)
