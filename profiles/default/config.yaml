# Local runs: Snakemake loads this workflow profile on every invocation, also together with
# --profile profiles/slurm, so it holds only settings that suit both (memory caps and file-system
# latency belong to the command line or the cluster profile).
# Print the shell commands of jobs.
printshellcmds: true
# Print the logs of failed jobs.
show-failed-logs: true
# Keep going with independent jobs when one fails, so a rerun has less to do.
keep-going: true
# Re-run jobs whose outputs were left incomplete by an interrupt (outputs are written atomically).
rerun-incomplete: true
