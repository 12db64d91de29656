# fleetcal_jobs_train: DUSt3R's confidence-aware loss, the LoRA / full fine-tuning
# loop, and CroCo's cross-view completion objective (croco.cc).
add_library(fleetcal_jobs_train STATIC train.cc croco.cc)
target_link_libraries(fleetcal_jobs_train PUBLIC fleetcal_jobs_model)
fleetcal_reuse_torch_pch(fleetcal_jobs_train)

fleetcal_add_test(jobs_train_test
  SOURCES train_test.cc croco_test.cc
  LIBS fleetcal_jobs_train fleetcal_jobs_data)
fleetcal_reuse_torch_pch(jobs_train_test)
