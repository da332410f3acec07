"""Planning in the learned model: simulated environment, RHEA / RMHC, baselines.

May import: ``config``, ``models``. Nothing here may read the real game's privileged state
(``tests/test_architecture.py``).
"""
