"""Fitting the world model and its heads on real episodes: the resumable epoch loop, the VAE, the
MDRNN, the frozen model's states, and the value, policy-prior and ensemble heads.

May import: ``config``, ``data``, ``files``, ``models``, ``planning`` (the simulator, to score a
model as the planner sees it), ``runs``, ``tracks``.
"""
