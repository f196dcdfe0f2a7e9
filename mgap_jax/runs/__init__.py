"""Runs: from a configuration to a result (the MGAP driver, the dynamic driver, sweeps,
studies), the results as data, their run directories, and the presets."""
