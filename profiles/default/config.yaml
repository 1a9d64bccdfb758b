# Local runs (picked up automatically by `snakemake` in this directory).
# Print the shell commands and reasons of each job.
printshellcmds: true
# Show why a job is (re)run.
show-failed-logs: true
# Keep going with independent jobs when one fails, so a rerun has less to do.
keep-going: true
# Re-run jobs whose outputs were left incomplete by an interrupt (render shards are written atomically).
rerun-incomplete: true
# Wait for output files on slow file systems.
latency-wait: 10
# Memory available to the scheduler in MB (24 GiB machine, leave room for the system).
resources:
  - mem_mb=20000
