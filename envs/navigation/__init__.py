"""PointGoal navigation: a disc robot with a 180 degree laser in walled arenas."""

from bcf_trl.envs.navigation.arena import TRAINING_ARENAS, UNSEEN_ARENAS, Arena, Layout, load_arena, parse_arena
from bcf_trl.envs.navigation.env import NavigationEnv

__all__ = ["TRAINING_ARENAS", "UNSEEN_ARENAS", "Arena", "Layout", "NavigationEnv", "load_arena", "parse_arena"]
