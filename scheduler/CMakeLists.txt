# fleetcal_web_render: the HTML that the web pages and the nightly report
# (tools/) both draw, the trajectory view first; common only, so a report
# needs neither the store nor ZeroMQ.
add_library(fleetcal_web_render STATIC html_text.cc trajectory_view.cc trajectory_svg.cc)
target_link_libraries(fleetcal_web_render PUBLIC fleetcal_common)

# fleetcal_scheduler: the broker (state machine, ROUTER loop, client helper).
# Never links libtorch: common + storage + ZeroMQ, and of jobs/ only the
# torch-free run config, which SUBMIT validates.
add_library(fleetcal_scheduler STATIC
  job_table.cc
  job_table_workers.cc
  run_graph.cc
  scheduler.cc
  scheduler_requests.cc
  scheduler_status.cc
  scheduler_adapters.cc
  scheduler_uploads.cc
  spool_finisher.cc
  submit_parts.cc
  client.cc
  submit_request.cc
  security.cc
)
target_link_libraries(fleetcal_scheduler PUBLIC fleetcal_common fleetcal_storage cppzmq
  PRIVATE fleetcal_jobs_config)

fleetcal_add_test(scheduler_test
  SOURCES job_table_test.cc job_table_counts_test.cc status_pages_test.cc scheduler_loop_test.cc
          client_flood_test.cc late_result_test.cc adapters_request_test.cc assign_spec_test.cc
  LIBS fleetcal_scheduler fleetcal_worker)

# CURVE with the ZAP handler in-process on loopback; SUBMIT: idempotency and
# the run config check.
fleetcal_add_test(security_test
  SOURCES security_test.cc submit_idempotency_test.cc submit_config_test.cc submit_parts_test.cc
  LIBS fleetcal_scheduler fleetcal_worker fleetcal_jobs_config)

# The read-only HTTP side: web page, JSON API, /metrics. Its own
# thread reads the loop's snapshots and a read-only store connection.
find_package(prometheus-cpp CONFIG REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)  # GLOBAL: tests/ link it too
target_sources(fleetcal_scheduler PRIVATE
  snapshot.cc metrics.cc ops.cc http_server.cc web_api.cc web_page.cc job_page.cc
  live_script.cc scene_metrics_html.cc web_artifacts.cc point_cloud_view.cc point_cloud_html.cc
  point_cloud_script.cc compare_view.cc compare_html.cc)
# The compare page runs the CLI's own comparison (tools/run_comparison, torch-free).
target_link_libraries(fleetcal_scheduler PUBLIC fleetcal_web_render
  PRIVATE prometheus-cpp::core PkgConfig::HTTPLIB fleetcal_tools_report)
fleetcal_add_test(http_server_test
  SOURCES http_server_test.cc point_cloud_view_test.cc run_page_test.cc
  LIBS fleetcal_scheduler PkgConfig::HTTPLIB)
