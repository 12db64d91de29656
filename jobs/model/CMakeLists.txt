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
fleetcal_reuse_torch_pch(jobs_model_test)

# tools/convert_checkpoint.py's test, where a python3 with torch exists (Debian's
# python3-torch lives in /usr/bin/python3, which a pyenv python3 may shadow).
set(FLEETCAL_TORCH_PYTHON "" CACHE FILEPATH "python3 with torch for the converter test")
if(NOT FLEETCAL_TORCH_PYTHON)
  find_program(_fleetcal_path_python3 python3)
  foreach(py /usr/bin/python3 ${_fleetcal_path_python3})
    if(EXISTS ${py} AND NOT FLEETCAL_TORCH_PYTHON)
      execute_process(COMMAND ${py} -c "import torch" RESULT_VARIABLE rc OUTPUT_QUIET ERROR_QUIET)
      if(rc EQUAL 0)
        set(FLEETCAL_TORCH_PYTHON ${py} CACHE FILEPATH "python3 with torch" FORCE)
      endif()
    endif()
  endforeach()
endif()
if(FLEETCAL_TORCH_PYTHON)
  add_test(NAME convert_checkpoint_test
    COMMAND ${FLEETCAL_TORCH_PYTHON} ${CMAKE_SOURCE_DIR}/tools/convert_checkpoint_test.py
            --fleetcal $<TARGET_FILE:fleetcal>
    WORKING_DIRECTORY ${CMAKE_SOURCE_DIR})
  set_tests_properties(convert_checkpoint_test PROPERTIES TIMEOUT 300)
else()
  message(STATUS "convert_checkpoint_test skipped: no python3 with torch")
endif()

# The model's subcommands alone (infer, bench model), for quick checks while the
# whole fleetcal binary builds; not part of `all`.
add_executable(fleetcal_model_cli EXCLUDE_FROM_ALL
  ${CMAKE_SOURCE_DIR}/tools/main.cc
  ${CMAKE_SOURCE_DIR}/tools/cmd_infer.cc
  ${CMAKE_SOURCE_DIR}/tools/cmd_bench_model.cc)
target_link_libraries(fleetcal_model_cli PRIVATE fleetcal_jobs_train CLI11::CLI11)
fleetcal_reuse_torch_pch(fleetcal_model_cli)
