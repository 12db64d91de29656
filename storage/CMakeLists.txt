# fleetcal_storage: filled in by its issue.
