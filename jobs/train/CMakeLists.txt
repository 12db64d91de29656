# fleetcal_jobs_train: filled in by its issue.
