"""Tuning planner parameters: our own NTBEA, an Optuna adapter, the thesis's search space.

May import: ``config``, ``evaluation``, ``executors``, ``files``, ``models``, ``runs``, ``tracks``,
``training``.
"""
