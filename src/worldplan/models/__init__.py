"""The world model: ConvVAE for vision, MDRNN for memory and prediction (with its value, policy
and ensemble heads), their checkpoints and the model directory that holds one world model.

May import: ``files``. Nothing else of the package: every other part builds on this one.
"""
