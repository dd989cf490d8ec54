"""The figures of a run, one module per kind: time series of the signals, and the geometry
(camera velocity, 3-D path, conditioning). :mod:`vsgen.runtime.io.plots` is the entry point."""
