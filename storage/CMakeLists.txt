add_library(fleetcal_storage STATIC
  sqlite_db.cc
  migrations.cc
  blobs.cc
  store.cc
  store_results.cc
  store_aliases.cc
  store_job_pages.cc
  adapter_lineage.cc
  fault_pause.cc
)
target_link_libraries(fleetcal_storage
  PUBLIC fleetcal_common
  PRIVATE SQLite::SQLite3)

fleetcal_add_test(storage_test
  SOURCES store_test.cc store_results_test.cc store_aliases_test.cc
          migrations_test.cc store_bench_test.cc store_job_pages_test.cc
          store_run_config_test.cc
  LIBS fleetcal_storage SQLite::SQLite3)
