# fleetcal_jobs_align: filled in by its issue.
