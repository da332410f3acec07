"""Model-free baselines trained and scored in the project's own harness, on the same game layer,
tracks and records as the planning agent: PPO from stable-baselines3 (the optional extra
``[baselines]``). stable-baselines3 is imported only when a baseline is trained or driven.

May import: ``config``, ``env``, ``files``, ``models`` (its checkpoint error), ``runs``, ``tracks``,
``training`` (figures). Only ``evaluation``, the commands and the CLI import it.
"""


class MissingBaselines(ImportError):
    """stable-baselines3 is not installed (the optional extra ``[baselines]``)."""
