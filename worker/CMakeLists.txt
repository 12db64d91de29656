# fleetcal_worker: filled in by its issue.
