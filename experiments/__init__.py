"""Experiments: scenarios, runner, metrics, logging, video, sweeps, bench and the qolo CLI."""
