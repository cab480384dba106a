"""What users run: the loop, the run log and its summary, plots, comparison, benchmarks."""
