"""Workflows, results on disk, rendering, the benchmark, the command line."""
