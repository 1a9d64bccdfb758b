"""Test harness: a single-node Slurm cluster (cluster.py) and workflow-run helpers (harness.py)."""
