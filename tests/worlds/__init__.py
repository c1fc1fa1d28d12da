"""Hand-built test worlds shared by tests and benchmarks."""
