"""Every numeric setting is checked where it is made: invalid values of every field of `EnvConfig`,
`SceneConfig`, `PPOConfig`, `HParams` and `RunConfig` are refused with one line naming the field, through
the library and through ``winjax train --set`` (exit code 2, no traceback)."""

import dataclasses
import math
import os
import subprocess
import sys
import types
import typing

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from winjax import cli
from winjax.checks import Rule
from winjax.env import config as env_config
from winjax.ppo import config as ppo_config
from winjax.ppo import hparams as ppo_hparams
from winjax.ppo import presets
from winjax.scene import config as scene_config

ROOT = os.path.join(os.path.dirname(__file__), "..")

# class -> (its rules, how to build one with one field changed)
CONFIGS = {
    env_config.EnvConfig: (env_config.FIELD_RULES, lambda **kw: env_config.EnvConfig(**kw)),
    scene_config.SceneConfig: (scene_config.FIELD_RULES, lambda **kw: scene_config.SceneConfig(**kw)),
    ppo_config.PPOConfig: (ppo_config.PPO_RULES, lambda **kw: ppo_config.PPOConfig(**kw)),
    ppo_hparams.HParams: (ppo_hparams.hparam_rules(), lambda **kw: ppo_hparams.HParams.create(**kw)),
    presets.RunConfig: (presets.RUN_RULES, lambda **kw: presets.RunConfig(**kw)),
}


def _numeric(tp) -> bool:
    """Whether a field's type holds numbers: int, float, jax.Array, X | None of one, tuples of them."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return any(_numeric(a) for a in args if a is not type(None))
    if origin is tuple:
        return all(a is Ellipsis or _numeric(a) for a in args)
    return tp in (int, float, jax.Array)


def numeric_fields(cls) -> list[str]:
    """By name; HParams' groups by their fields' flat names (``reset_fraction``)."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if cls is ppo_hparams.HParams and f.name == "strategies":
            for group, values in ppo_hparams.HParams.create().strategies.items():
                out += [f"{group}_{name}" for name in numeric_fields(type(values))]
        elif cls is ppo_hparams.HParams and dataclasses.is_dataclass(hints[f.name]):
            out += [f"{f.name}_{name}" for name in numeric_fields(hints[f.name])]
        elif _numeric(hints[f.name]):
            out.append(f.name)
    return out


def _default(cls, name):
    if cls is ppo_hparams.HParams:
        return np.asarray(getattr(ppo_hparams.HParams.create(), name)).item()
    field = next(f for f in dataclasses.fields(cls) if f.name == name)
    return field.default if field.default is not dataclasses.MISSING else field.default_factory()


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_every_numeric_field_has_a_rule(cls):
    """A field added without a rule fails here, so it cannot escape the checks below."""
    rules, _ = CONFIGS[cls]
    assert numeric_fields(cls), cls
    assert sorted(rules) == sorted(numeric_fields(cls))


def bad_numbers(rule: Rule) -> st.SearchStrategy:
    """Single values ``rule`` forbids, whatever the field: by type, by finiteness, and by its bounds."""
    options = [st.just(math.nan), st.just(-math.inf), st.just("1"), st.just(True)]
    if not rule.infinite:
        options.append(st.just(math.inf))
    if not rule.optional:
        options.append(st.just(None))
    if rule.integer:
        options.append(st.floats(allow_nan=False, allow_infinity=False))  # 4.0 is no count either
        if math.isfinite(rule.low):
            options.append(st.integers(max_value=int(rule.low) - (0 if rule.low_open else 1)))
        if math.isfinite(rule.high):
            options.append(st.integers(min_value=int(rule.high) + (0 if rule.high_open else 1)))
    else:
        # The floats just past a closed bound are its neighbours (not -0.0, which equals 0.0).
        finite = dict(allow_nan=False, allow_infinity=False)
        if math.isfinite(rule.low):
            top = rule.low if rule.low_open else math.nextafter(rule.low, -math.inf)
            options.append(st.floats(max_value=top, **finite))
        if math.isfinite(rule.high):
            bottom = rule.high if rule.high_open else math.nextafter(rule.high, math.inf)
            options.append(st.floats(min_value=bottom, **finite))
    return st.one_of(options)


def bad_values(rule: Rule, shape: tuple, default) -> st.SearchStrategy:
    """Values of a field of ``shape`` that ``rule`` forbids: a bad number, or a tuple of the wrong
    length, or a number where a tuple belongs, or a valid tuple with one bad item."""
    if not shape:
        return bad_numbers(rule)
    default = tuple(default)
    options = [st.just(0.5)]
    if shape[0] is not None:
        options.append(st.just(default + default[:1]))
        options.append(st.just(default[:-1]))

    def one_bad(i):
        return bad_values(rule, shape[1:], default[i]).map(lambda v: default[:i] + (v,) + default[i + 1 :])

    options.append(st.integers(0, len(default) - 1).flatmap(one_bad))
    return st.one_of(options)


@st.composite
def bad_setting(draw, cls):
    rules, _ = CONFIGS[cls]
    name = draw(st.sampled_from(sorted(rules)))
    rule = rules[name]
    return name, draw(bad_values(rule, rule.shape, _default(cls, name)))


def _refused(cls, name, value):
    _, build = CONFIGS[cls]
    with pytest.raises(ValueError) as e:
        build(**{name: value})
    text = str(e.value)
    assert text.startswith(f"{cls.__name__}.{name}") and "\n" not in text, (name, value, text)
    return text


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_invalid_values_are_refused_naming_the_field(cls, data):
    name, value = data.draw(bad_setting(cls))
    text = _refused(cls, name, value)
    assert "must be" in text and "got" in text


def _storable(value, dtype) -> bool:
    """Whether ``value`` is a number an array of ``dtype`` (or float32) holds unchanged."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if isinstance(value, int):
        return abs(value) < 2**31
    with np.errstate(over="ignore"):
        return math.isnan(value) or float(np.float32(value)) == value


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_hparams_replace_and_stacked_values_are_checked(data):
    """``HParams.replace`` checks as ``create`` does; a stacked array is checked element by element."""
    name, value = data.draw(bad_setting(ppo_hparams.HParams))
    hp = ppo_hparams.HParams.create()
    with pytest.raises(ValueError, match=rf"^HParams\.{name}"):
        hp.replace(**{name: value})
    if _storable(value, np.asarray(getattr(hp, name)).dtype):
        stacked = ppo_hparams.stack_hparams([hp, hp])
        good = np.asarray(getattr(hp, name))
        column = np.array([good, value], dtype=np.float64 if isinstance(value, float) else good.dtype)
        *group, field = ppo_hparams.hparam_path(name)
        owner = getattr(stacked, group[0]) if group else stacked
        bad = dataclasses.replace(owner, **{field: jnp.asarray(column)})  # unchecked on purpose
        if group and group[0] in stacked.strategies:
            bad = dataclasses.replace(stacked, strategies={**stacked.strategies, group[0]: bad})
        elif group:
            bad = dataclasses.replace(stacked, **{group[0]: bad})
        with pytest.raises(ValueError, match=rf"^HParams\.{name}"):
            ppo_hparams.check_hparams(bad)


def test_zero_and_negative_sizes_are_refused_in_a_line():
    assert (
        _refused(ppo_config.PPOConfig, "num_envs", -4) == "PPOConfig.num_envs must be an integer >= 1, got -4"
    )
    for name in ("num_envs", "unroll_length", "num_minibatches", "num_epochs"):
        _refused(ppo_config.PPOConfig, name, 0)
    assert _refused(env_config.EnvConfig, "nthread", -1).startswith(
        "EnvConfig.nthread must be an integer >= 0"
    )


def test_combinations_are_checked_with_the_fields_named():
    PPOConfig = ppo_config.PPOConfig
    with pytest.raises(ValueError, match="PPOConfig.num_minibatches must divide the batch evenly"):
        PPOConfig(num_envs=3, unroll_length=3, num_minibatches=2)
    with pytest.raises(
        ValueError, match=r"PPOConfig.demo_slot must lie in \[0, num_envs \* unroll_length = 4\]"
    ):
        PPOConfig(num_envs=2, unroll_length=2, num_minibatches=1, demo_slot=5)
    with pytest.raises(ValueError, match="SceneConfig.control_dt .* whole multiple of physics_dt"):
        scene_config.SceneConfig(control_dt=1 / 60, physics_dt=1 / 100)
    # Lists are taken as tuples (hashable configs); numpy integers as integers.
    assert PPOConfig(policy_hidden=[np.int64(8), 4]).policy_hidden == (8, 4)
    assert ppo_hparams.HParams.create(demo_updates=np.int32(3)).demo_updates.dtype == jnp.int32


# capsys is read (and so emptied) around every example.
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_cli_bad_settings_are_one_line_with_exit_code_2(data, capsys):
    section, cls = data.draw(
        st.sampled_from(
            [
                ("env", env_config.EnvConfig),
                ("env.scene", scene_config.SceneConfig),
                ("ppo", ppo_config.PPOConfig),
                ("hp", ppo_hparams.HParams),
                ("run", presets.RunConfig),
            ]
        )
    )
    # Text that parses to the value: a string such as "1" would be a valid setting on the command line.
    name, value = data.draw(bad_setting(cls).filter(lambda nv: "'" not in repr(nv[1])))
    text = ",".join(map(str, value)) if isinstance(value, tuple) else str(value)
    capsys.readouterr()
    assert cli.main(["train", "--show", "--set", f"{section}.{name}={text}"]) == 2
    out, err = capsys.readouterr()
    assert not out and err.count("\n") == 1 and err.startswith("winjax: error: ") and name in err, err


def test_cli_process_exits_2_with_one_line_and_no_traceback():
    env = dict(os.environ, PYTHONPATH=os.path.abspath(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "winjax.cli", "train", "--set", "ppo.num_envs=-4"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == "winjax: error: PPOConfig.num_envs must be an integer >= 1, got -4\n"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--show", "--seeds", "0"], "RunConfig.seeds must be an integer >= 1, got 0"),
        (["bench", "env", "--batch", "16", "0"], "--batch[1] must be an integer >= 1, got 0"),
        (["bench", "train", "--no-brax", "--reps", "0"], "--reps must be an integer >= 1, got 0"),
        (
            ["bench", "train", "--no-brax", "--num-envs", "-4"],
            "--num-envs[0] must be an integer >= 1, got -4",
        ),
        (["render", "--width", "0"], "--width must be an integer >= 1, got 0"),
    ],
)
def test_other_subcommands_refuse_bad_numbers_in_one_line(argv, message, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
