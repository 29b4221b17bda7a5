"""Franka Emika Panda maximum-manipulability reacher.

``model`` is the physics (the arm on a table, from the published DH parameters),
``env`` the task (reward, observation, episodes) on top of it.
"""

from bcf_trl.envs.panda.env import OBS_DIM, PandaReachEnv
from bcf_trl.envs.panda.model import EE_SITE, build_panda_model, build_panda_spec
from bcf_trl.envs.panda.physics import PandaKinematics, manipulability

__all__ = ["EE_SITE", "OBS_DIM", "PandaKinematics", "PandaReachEnv", "build_panda_model", "build_panda_spec", "manipulability"]
