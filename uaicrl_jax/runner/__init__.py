"""Orchestration around the compiled loop: CLI, checkpoints, logging, plots."""
