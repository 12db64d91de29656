# fleetcal_jobs_align: focal (Eq. 2), Procrustes init along the spanning tree,
# robust global alignment (Eq. 6, 9), pseudo-labels (Eq. 10). Eigen; the one
# libtorch translation unit (the same solver on a CUDA device) is its own
# library so the other files compile without the torch header.
add_library(fleetcal_jobs_align_torch STATIC optimizer_torch.cc)
target_link_libraries(fleetcal_jobs_align_torch PUBLIC fleetcal_common Eigen3::Eigen)
fleetcal_use_torch(fleetcal_jobs_align_torch)

add_library(fleetcal_jobs_align STATIC
  align.cc
  focal.cc
  init.cc
  optimizer.cc
  pseudo_labels.cc
  solver_sides.cc
  benchmark_io.cc
)
target_link_libraries(fleetcal_jobs_align PUBLIC fleetcal_common Eigen3::Eigen
  PRIVATE fleetcal_jobs_align_torch)

# The Ceres inner solver (optimizer_ceres.cc), which `fleetcal bench align`
# compares with the Eigen one; no job runs it. Its own library, so that only
# it sees the Ceres headers and only the bench links Ceres.
add_library(fleetcal_jobs_align_ceres STATIC optimizer_ceres.cc)
target_link_libraries(fleetcal_jobs_align_ceres PUBLIC fleetcal_jobs_align PRIVATE Ceres::ceres)

fleetcal_add_test(jobs_align_test
  SOURCES focal_test.cc align_test.cc optimizer_test.cc optimizer_ceres_test.cc known_focal_test.cc
    pseudo_labels_test.cc
  LIBS fleetcal_jobs_align fleetcal_jobs_align_ceres)
# The solver's hot loops carry `omp simd` (vectorized reductions without
# -ffast-math); no OpenMP runtime is used.
set_source_files_properties(optimizer.cc PROPERTIES COMPILE_OPTIONS "-fopenmp-simd;-O3")
