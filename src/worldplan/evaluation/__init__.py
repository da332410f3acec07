"""Running agents and models against the real game and inside the model: dreams, play,
benchmarks, the model and planner tests, records and the headline.

May import: everything below the experiments (``baselines``, ``config``, ``data``, ``env``,
``executors``, ``files``, ``models``, ``planning``, ``policies``, ``pretrained``, ``runs``,
``tracks``, ``training``); not ``tuning``, ``iterate``, ``shipping``, ``recipe`` or the commands.
"""
