"""Environments by name: what a checkpoint records of the env it trained on, and how it rebuilds it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from winjax.env.config import EnvConfig
from winjax.env.core import Env, make_env


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """A named environment.

    Attributes:
        env_type: the class of its envs (each has a ``config`` of ``config_type``).
        config_type: its frozen config dataclass.
        make: builds an env from a config.
    """

    env_type: type
    config_type: type
    make: Callable[[Any], Any]


ENVS: dict[str, EnvSpec] = {"window": EnvSpec(Env, EnvConfig, make_env)}


def env_name(env) -> str | None:
    """The registry name of ``env``'s kind; None for an env the registry does not know."""
    for name, spec in ENVS.items():
        if isinstance(env, spec.env_type):
            return name
    return None
