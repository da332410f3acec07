"""Tuning planner parameters: our own NTBEA, an Optuna adapter, the thesis's search space."""
