# jobs/: the science, no sockets. One library per stage of the method, in the
# order of the paper's pipeline; fleetcal_jobs is all of them plus the handlers.
# Without torch (FLEETCAL_WITH_TORCH=OFF) only the run config below.
if(FLEETCAL_WITH_TORCH)
  add_subdirectory(data)
  add_subdirectory(model)
  add_subdirectory(align)
  add_subdirectory(train)
  add_subdirectory(eval)
endif()

# The run config is torch-free so that clients validate it without libtorch.
add_library(fleetcal_jobs_config STATIC run_config.cc)
target_link_libraries(fleetcal_jobs_config PUBLIC fleetcal_common)
fleetcal_add_test(run_config_test SOURCES run_config_test.cc LIBS fleetcal_jobs_config)

add_library(fleetcal_jobs INTERFACE)
foreach(stage fleetcal_jobs_config fleetcal_jobs_data fleetcal_jobs_model fleetcal_jobs_align
              fleetcal_jobs_align_ceres fleetcal_jobs_train fleetcal_jobs_eval fleetcal_jobs_handlers)
  if(TARGET ${stage})
    target_link_libraries(fleetcal_jobs INTERFACE ${stage})
  endif()
endforeach()
target_link_libraries(fleetcal_jobs INTERFACE fleetcal_common)

# The job handlers that chain the stages (calibrate, evaluate).
if(TARGET fleetcal_jobs_model AND TARGET fleetcal_jobs_train AND TARGET fleetcal_jobs_eval AND TARGET fleetcal_jobs_data)
  add_library(fleetcal_jobs_handlers STATIC
    handlers/pipeline.cc
    handlers/calibrate.cc
    handlers/label_quality.cc
    handlers/evaluate.cc
  )
  target_link_libraries(fleetcal_jobs_handlers PUBLIC
    fleetcal_jobs_config fleetcal_jobs_data fleetcal_jobs_model fleetcal_jobs_train fleetcal_jobs_align
    fleetcal_jobs_eval fleetcal_common)
  fleetcal_reuse_torch_pch(fleetcal_jobs_handlers)
  target_link_libraries(fleetcal_jobs INTERFACE fleetcal_jobs_handlers)
  fleetcal_add_test(jobs_handlers_test SOURCES handlers/handlers_test.cc handlers/bad_inputs_test.cc
    handlers/oracle_test.cc handlers/label_quality_test.cc
    LIBS fleetcal_jobs_handlers opencv_imgcodecs)
  fleetcal_reuse_torch_pch(jobs_handlers_test)
  # The released model through both jobs on the CPU: minutes and GiB, so
  # outside the default set (scripts/test.sh runs -LE 'gpu|released').
  fleetcal_add_test(jobs_released_test SOURCES handlers/released_test.cc
    LIBS fleetcal_jobs_handlers LABELS released TIMEOUT 7200)
  fleetcal_reuse_torch_pch(jobs_released_test)
endif()
