# fleetcal_jobs_eval: ATE, AFE, rotation and point errors (Eq. 11-12),
# accuracy/completeness (nanoflann), TUM trajectories and PLY exports.
add_library(fleetcal_jobs_eval STATIC
  metrics.cc
  export.cc
  reconstruction.cc
  colmap_text.cc
  align_benchmark.cc
)
target_link_libraries(fleetcal_jobs_eval PUBLIC fleetcal_jobs_align fleetcal_common Eigen3::Eigen)

fleetcal_add_test(jobs_eval_test
  SOURCES metrics_test.cc export_test.cc colmap_text_test.cc align_benchmark_test.cc
  LIBS fleetcal_jobs_eval)
