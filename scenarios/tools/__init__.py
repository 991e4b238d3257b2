"""User tools over the engine: command line, sweeps, SSP/container export, benchmarks."""
