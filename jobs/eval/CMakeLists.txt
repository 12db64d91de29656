# fleetcal_jobs_eval: filled in by its issue.
