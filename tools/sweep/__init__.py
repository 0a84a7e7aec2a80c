"""Sweeps: hundreds of simulated runs on Dask (issue 15), `python -m tools.sweep`.

spec (the TOML spec) -> sampling (grid / Latin hypercube, seeds) -> plan (each run's
arguments and key) -> engine (Dask: LocalCluster or a cluster) -> task (one run on a worker)
-> journal (results.jsonl, resume) -> table (results.csv / .parquet) -> report (report.md,
heatmaps). bench: the scaling and overhead benchmark.
"""
