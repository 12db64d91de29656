# integration tests and end-to-end scripts.

# The web page (headless Chromium), /metrics and `fleetcal logs` (issue 8).
if(TARGET fleetcal_test_worker)
  fleetcal_add_test(web_test
    SOURCES web_test.cc
    LIBS fleetcal_scheduler PkgConfig::HTTPLIB
    TIMEOUT 180)
  target_compile_definitions(web_test PRIVATE
    FLEETCAL_BIN="$<TARGET_FILE:fleetcal>"
    TEST_WORKER_BIN="$<TARGET_FILE:fleetcal_test_worker>")
  add_dependencies(web_test fleetcal fleetcal_test_worker)
endif()
