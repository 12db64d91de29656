# fleetcal_scheduler: the broker (state machine, ROUTER loop, client helper).
# Never links libtorch: common + storage + ZeroMQ only.
add_library(fleetcal_scheduler STATIC
  job_table.cc
  run_graph.cc
  scheduler.cc
  scheduler_requests.cc
  client.cc
)
target_link_libraries(fleetcal_scheduler PUBLIC fleetcal_common fleetcal_storage cppzmq)

fleetcal_add_test(scheduler_test
  SOURCES job_table_test.cc
  LIBS fleetcal_scheduler)
