"""Benchmarks behind `vtdp bench`."""
