"""The CarRacing-v3 layer. Privileged state lives in ``worldplan.env.privileged``.

May import: ``config``.
"""

from worldplan.env.car_racing import ACTION_HIGH, ACTION_LOW, NO_OP, CarRacingEnv, make_env

__all__ = ["ACTION_HIGH", "ACTION_LOW", "NO_OP", "CarRacingEnv", "make_env"]
