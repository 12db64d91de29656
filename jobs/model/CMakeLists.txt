# fleetcal_jobs_model: filled in by its issue.
