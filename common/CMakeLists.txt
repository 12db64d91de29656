add_library(fleetcal_common STATIC
  status.cc
  safetensors.cc
  sha256.cc
  fs.cc
  logging.cc
  ids.cc
  geometry.cc
  protocol.cc
  assign_message.cc
  result_message.cc
  running_entry.cc
  hello_message.cc
  heartbeat_message.cc
  chunk_message.cc
  log_message.cc
  credit_message.cc
  ack_message.cc
  welcome_message.cc
  worker_cancel_message.cc
  error_message.cc
  segment_list.cc
  curve.cc
  trajectory_alignment.cc
)
target_link_libraries(fleetcal_common
  PUBLIC nlohmann_json::nlohmann_json spdlog::spdlog Eigen3::Eigen Threads::Threads cppzmq
  PRIVATE OpenSSL::Crypto)

fleetcal_add_test(common_test
  SOURCES status_test.cc safetensors_test.cc sha256_test.cc
  LIBS fleetcal_common)

# The wire codec and the segment list.
fleetcal_add_test(common_protocol_test
  SOURCES protocol_test.cc worker_messages_test.cc control_messages_test.cc segment_list_test.cc
  LIBS fleetcal_common)

fleetcal_add_test(geometry_test SOURCES geometry_test.cc trajectory_alignment_test.cc
  LIBS fleetcal_common)

# CURVE key files and socket options.
fleetcal_add_test(curve_test SOURCES curve_test.cc LIBS fleetcal_common)
