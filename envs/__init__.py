"""The MuJoCo tasks, constructed by name.

>>> from bcf_trl.envs import make_env
>>> env = make_env("nav", batch_size=[4])
"""

from __future__ import annotations

from typing import Any

from torchrl.envs import EnvBase

from bcf_trl.exceptions import ConfigError

ENV_NAMES = ("nav", "panda")


def make_env(name: str, **options: Any) -> EnvBase:
    """Builds a task by name.

    Args:
        name: ``"nav"`` (PointGoal navigation) or ``"panda"`` (maximum-manipulability reacher).
        **options: keyword options of the task's constructor.

    Returns:
        A batched TorchRL environment.
    """
    if name == "nav":
        from bcf_trl.envs.navigation import NavigationEnv

        return NavigationEnv(**options)
    if name == "panda":
        from bcf_trl.envs.panda import PandaReachEnv

        return PandaReachEnv(**options)
    raise ConfigError(f"env: unknown environment {name!r}; choose one of {list(ENV_NAMES)}")


__all__ = ["ENV_NAMES", "make_env"]
