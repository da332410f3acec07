"""Planning in the learned model (SPEC parts 5-6): simulated environment, RHEA / RMHC, baselines.

Nothing here may read the real game's privileged state (``tests/test_architecture.py``).
"""
