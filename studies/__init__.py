"""Studies on top of the runtime: Monte Carlo sweeps, the reproduction report, the benchmark."""
