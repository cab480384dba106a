"""What users run: the run builder, one run and its folder, the loop, the run log and its summary, plots,
comparison, benchmarks."""
