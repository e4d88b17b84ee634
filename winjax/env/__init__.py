"""The window task as pure functions over ``EnvState``."""

from winjax.env.config import EnvConfig
from winjax.env.core import Env, arm_window_distance, make_env, observe, reset, step, step_autoreset

__all__ = [
    "Env",
    "EnvConfig",
    "arm_window_distance",
    "make_env",
    "observe",
    "reset",
    "step",
    "step_autoreset",
]
