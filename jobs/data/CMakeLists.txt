# fleetcal_jobs_data: filled in by its issue.
