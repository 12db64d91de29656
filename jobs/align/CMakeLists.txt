# fleetcal_jobs_align: focal (Eq. 2), Procrustes init along the spanning tree,
# robust global alignment (Eq. 6, 9), pseudo-labels (Eq. 10). Eigen only.
add_library(fleetcal_jobs_align STATIC
  align.cc
  focal.cc
  init.cc
  optimizer.cc
  benchmark_io.cc
)
target_link_libraries(fleetcal_jobs_align PUBLIC fleetcal_common Eigen3::Eigen)

fleetcal_add_test(jobs_align_test
  SOURCES focal_test.cc align_test.cc
  LIBS fleetcal_jobs_align)
