# fleetcal_jobs_model: DUSt3R in libtorch (official parameter names), checkpoints,
# preprocessing, batched pair inference, LoRA adapters. Four torch translation
# units (layers, dust3r, lora, inference) keep the 2-core CI build short.
add_library(fleetcal_jobs_model STATIC
  config.cc
  hashgen.cc
  layers.cc
  dust3r.cc
  lora.cc
  inference.cc
)
target_link_libraries(fleetcal_jobs_model
  PUBLIC fleetcal_common opencv_core opencv_imgproc opencv_imgcodecs)
target_include_directories(fleetcal_jobs_model SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
fleetcal_use_torch(fleetcal_jobs_model PUBLIC)

fleetcal_add_test(jobs_model_test
  SOURCES model_test.cc lora_test.cc
  LIBS fleetcal_jobs_model)
target_precompile_headers(jobs_model_test REUSE_FROM fleetcal_jobs_model)
