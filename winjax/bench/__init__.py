"""Benchmarks that are part of the package: wall-clock to convergence (`winjax.bench.convergence`)."""
