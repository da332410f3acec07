"""Model-free baselines trained and scored in the project's own harness, on the same game layer,
tracks and records as the planning agent: PPO from stable-baselines3 (the optional extra
``[baselines]``). May import ``config``, ``env``, ``tracks``, ``files``, ``runs`` and
``training.figures``; nothing in the world model, planning or data packages imports it, and
stable-baselines3 is imported only when a baseline is trained or driven."""


class MissingBaselines(ImportError):
    """stable-baselines3 is not installed (the optional extra ``[baselines]``)."""
