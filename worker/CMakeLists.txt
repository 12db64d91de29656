# fleetcal_worker: the DEALER side; runs handlers from a registry. Links
# fleetcal_common only (fleetcal_jobs registers the product kinds from tools/).
add_library(fleetcal_worker STATIC
  worker.cc
  worker_transfer.cc
)
target_link_libraries(fleetcal_worker PUBLIC fleetcal_common cppzmq)

# The handshake against a scripted scheduler (a bare ROUTER on loopback).
fleetcal_add_test(worker_test
  SOURCES worker_handshake_test.cc
  LIBS fleetcal_worker)
