# fleetcal_scheduler: filled in by its issue.
