# fleetcal_jobs_data: segment readers (native, TUM RGB-D), the Waymo importer
# and the synthetic driving-segment generator. No torch here.
find_package(Protobuf REQUIRED)
# Generated classes of waymo_frame.proto, private to the importer and its test.
add_library(fleetcal_waymo_proto STATIC waymo_frame.proto)
protobuf_generate(TARGET fleetcal_waymo_proto LANGUAGE cpp)
target_link_libraries(fleetcal_waymo_proto PUBLIC protobuf::libprotobuf)
target_include_directories(fleetcal_waymo_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})

add_library(fleetcal_jobs_data STATIC
  segment.cc
  image_header.cc
  tum.cc
  synth.cc
  synth_scene.cc
  synth_render.cc
  tfrecord.cc
  waymo_import.cc
)
target_link_libraries(fleetcal_jobs_data
  PUBLIC fleetcal_common Eigen3::Eigen opencv_core
  PRIVATE opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json fleetcal_waymo_proto)
target_include_directories(fleetcal_jobs_data SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

fleetcal_add_test(jobs_data_test
  SOURCES segment_test.cc synth_test.cc tum_test.cc waymo_import_test.cc tfrecord_test.cc
  LIBS fleetcal_jobs_data fleetcal_waymo_proto opencv_imgcodecs opencv_imgproc nlohmann_json::nlohmann_json)
