# fleetcal_jobs_model: DUSt3R in libtorch (official parameter names), checkpoints,
# preprocessing, batched pair inference, LoRA adapters.
add_library(fleetcal_jobs_model STATIC
  config.cc
  layers.cc
  dust3r.cc
  hashgen.cc
  lora.cc
)
target_link_libraries(fleetcal_jobs_model PUBLIC fleetcal_common)
fleetcal_use_torch(fleetcal_jobs_model PUBLIC)

fleetcal_add_test(jobs_model_test
  SOURCES model_test.cc
  LIBS fleetcal_jobs_model)
target_precompile_headers(jobs_model_test REUSE_FROM fleetcal_jobs_model)
