"""Studies built on simulations: scenario files and the paper's cases, the gravity-compensation
procedure, parameter sweeps on Dask, the paper's controller against the baselines."""
