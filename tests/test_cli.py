"""``winjax train`` / ``winjax eval``: presets, typed overrides, one-line errors, and a tiny end-to-end
run on the C MuJoCo env that trains, resumes and evaluates its checkpoint."""

import dataclasses
import json
import os

import driver_runs as runs
import jax.numpy as jnp
import numpy as np
import pytest

from winjax import cli, interrupts
from winjax.bench import provenance
from winjax.ppo.presets import apply_overrides, preset


def test_presets_and_typed_overrides():
    p = preset("quick")
    assert p.env.backend == "c" and p.ppo.num_envs == 64
    q = apply_overrides(
        p,
        [
            "ppo.num_envs=128",
            "env.max_steps=500",
            "hp.policy_lr=1e-4",
            "ppo.policy_hidden=32,16",
            "ppo.target_kl=none",
            "ppo.normalize_obs=false",
            "env.scene.window_size=0.5,0.4,0.03",
            "run.eval_steps=none",
            "hp.demo_updates=7",
        ],
    )
    assert q.ppo.num_envs == 128 and q.env.max_steps == 500 and q.ppo.policy_hidden == (32, 16)
    assert q.ppo.target_kl is None and q.ppo.normalize_obs is False
    assert q.env.scene.window_size == (0.5, 0.4, 0.03) and q.run.eval_steps is None
    assert q.hp.policy_lr.dtype == jnp.float32 and np.isclose(float(q.hp.policy_lr), 1e-4)
    assert q.hp.demo_updates.dtype == jnp.int32 and int(q.hp.demo_updates) == 7
    assert preset("paper").ppo == dataclasses.replace(preset("paper").ppo)  # frozen, comparable
    assert preset("paper").ppo.num_envs == 1 and preset("paper").ppo.unroll_length == 4000
    assert preset("gpu").env.backend == "mjx" and preset("gpu").ppo.num_envs >= 4096
    m1 = q.m1()  # everything but the demonstrations kept
    assert m1.ppo.demo_slot == 0 and q.ppo.demo_slot > 0 and int(m1.hp.demo_updates) == 0
    assert m1.hp.demo_updates.dtype == jnp.int32 and m1.ppo.num_envs == 128 and m1.env == q.env


def test_one_namespace_of_preset_names():
    import winjax
    from winjax import configs
    from winjax.experiments import ConvergencePreset
    from winjax.ppo.presets import Preset

    kinds = configs.names()  # raises where a name means two things
    assert {"quick", "paper", "gpu", "shaped-protocol", "paper-task"} <= set(kinds)
    shaped = [n for n, k in kinds.items() if k == "experiment" and not n.startswith("paper-task")]
    assert shaped and all(n.startswith("shaped-") for n in shaped)
    assert isinstance(winjax.get_config("paper"), Preset) and winjax.get_config("paper").ppo.num_envs == 1
    assert isinstance(winjax.get_config("shaped-protocol"), ConvergencePreset)
    with pytest.raises(ValueError, match="unknown preset 'fast': choose one of quick"):
        winjax.get_config("fast")


@pytest.mark.parametrize(
    "override, message",
    [
        ("ppo.num_env=3", "unknown setting ppo.num_env (did you mean 'num_envs'?)"),
        ("ppo.num_envs=abc", "ppo.num_envs: expected an integer, got 'abc'"),
        ("hp.policy_lr=fast", "hp.policy_lr: expected a number"),
        ("env.max_steps=0", "EnvConfig.max_steps must be an integer in [1, 2147483647], got 0"),
        ("ppo.num_envs=-4", "PPOConfig.num_envs must be an integer >= 1, got -4"),
        ("env.nthread=-1", "EnvConfig.nthread must be an integer >= 0 (0: all CPUs), got -1"),
        ("hp.gamma=nan", "HParams.gamma must be a finite number in [0, 1], got nan"),
        ("run.eval_every=0", "RunConfig.eval_every must be an integer >= 1, got 0"),
        ("ppo.num_minibatches=3", "not divisible by num_minibatches = 3"),
        ("ppo.policy=beta", "ppo.policy: expected one of gaussian, tanh"),
        ("num_envs=3", "must start with one of env., ppo., hp., run."),
        ("ppo.num_envs", "not of the form section.field=value"),
        ("env.scene=1", "env.scene is a group of settings"),
    ],
)
def test_user_mistakes_are_one_clear_line(override, message, capsys):
    assert cli.main(["train", "--show", "--set", override]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err, err


def test_help_shows_every_default(capsys):
    with pytest.raises(SystemExit):
        cli.main(["train", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for default in ("(default: quick)", "(default: False)", "--ppo.num-envs INT"):
        assert default in out
    # Every config field is a flag whose default is the chosen preset's, with its docstring as help.
    with pytest.raises(SystemExit):
        cli.main(["train", "--preset", "paper", "--help"])
    paper = " ".join(capsys.readouterr().out.split())
    assert "environments stepped in parallel (vmapped) during the rollout. (default: 1)" in paper
    assert "--env.scene.window-mass FLOAT" in paper and "--hp.reset-fraction FLOAT" in paper
    with pytest.raises(SystemExit):
        cli.main(["eval", "--help"])
    assert "the run's own eval starts (default: None)" in " ".join(capsys.readouterr().out.split())


def test_train_keeps_a_compilation_cache_it_says_where_and_how_to_move(capsys, monkeypatch):
    from winjax.runtime import compilation_cache_dir

    with pytest.raises(SystemExit):
        cli.main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--compilation-cache DIR" in text and "$WINJAX_JAX_CACHE" in text and "'none'" in text
    monkeypatch.setenv("WINJAX_JAX_CACHE", "/tmp/from-env")
    assert compilation_cache_dir() == "/tmp/from-env" and compilation_cache_dir("/tmp/flag") == "/tmp/flag"
    assert compilation_cache_dir("none") is None
    monkeypatch.setenv("WINJAX_JAX_CACHE", "none")
    assert compilation_cache_dir() is None
    monkeypatch.delenv("WINJAX_JAX_CACHE")
    assert compilation_cache_dir().endswith(os.path.join(".cache", "winjax", "jax"))


def test_python_dash_m_winjax_is_the_winjax_command():
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "winjax", "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0 and "usage: " in proc.stdout and "train" in proc.stdout, proc.stderr


def test_every_subcommand_help_lists_every_option_with_its_default():
    """Walks the whole ``winjax`` parser tree: each option has a help text, so --help shows its default
    (or, where the default is None, says in its help what it falls back on)."""
    import argparse

    from winjax.runtime import HelpFormatter

    def walk(parser, path):
        yield path, parser
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from walk(sub, path + [name])

    seen = set()
    for path, parser in walk(cli.build_parser(), ["winjax"]):
        seen.add(" ".join(path))
        if len(path) > 1:
            assert parser.formatter_class is HelpFormatter, path
        for action in parser._actions:
            if (
                isinstance(action, (argparse._HelpAction, argparse._SubParsersAction))
                or not action.option_strings
            ):
                continue
            assert action.help, (
                f"{' '.join(path)} {action.option_strings[0]} has no help (so no default shown)"
            )
    for command in (
        "train",
        "eval",
        "export",
        "render",
        "demos record",
        "demos check",
        "demos import",
        "demos export",
        "bench env",
        "bench train",
        "bench convergence",
    ):
        assert f"winjax {command}" in seen, command


def test_config_flags_and_set_overrides_agree(capsys):
    """``--ppo.num-envs 8`` is ``--set ppo.num_envs=8``; ``--set`` is applied after the flags."""
    flags = [
        "--ppo.num-envs",
        "8",
        "--hp.gamma",
        "0.9",
        "--env.scene.window-mass",
        "9",
        "--ppo.policy-hidden",
    ]
    assert cli.main(["train", "--show", *flags, "32", "16", "--ppo.normalize-obs", "False"]) == 0
    by_flags = json.loads(capsys.readouterr().out)
    sets = ["ppo.num_envs=8", "hp.gamma=0.9", "env.scene.window_mass=9", "ppo.policy_hidden=32,16"]
    assert cli.main(["train", "--show", "--set", *sets, "ppo.normalize_obs=false"]) == 0
    assert json.loads(capsys.readouterr().out) == by_flags
    assert by_flags["ppo"]["num_envs"] == 8 and by_flags["ppo"]["policy_hidden"] == [32, 16]
    assert cli.main(["train", "--show", "--ppo.num-envs", "8", "--set", "ppo.num_envs=16"]) == 0
    assert json.loads(capsys.readouterr().out)["ppo"]["num_envs"] == 16


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--ppo.num-envs", "-4"], "PPOConfig.num_envs must be an integer >= 1, got -4"),
        (["--ppo.num-env", "3"], "Unrecognized options: --ppo.num-env, 3 (did you mean --ppo.num-envs?)"),
        (["--ppo.num-envs", "abc"], "--ppo.num-envs: invalid literal for int()"),
        (["--ppo.policy", "beta"], "invalid choice 'beta' for argument '--ppo.policy'"),
        (["--hp.gamma", "nan"], "HParams.gamma must be a finite number in [0, 1], got nan"),
        (["--ppo.num-minibatches", "3"], "not divisible by num_minibatches = 3"),
    ],
)
def test_bad_flags_are_one_clear_line(flags, message, capsys):
    assert cli.main(["train", "--show", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err, err


def test_show_prints_the_resolved_settings(capsys):
    assert cli.main(["train", "--preset", "paper", "--show", "--seeds", "3", "--demo-updates", "5"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["run"]["seeds"] == 3 and shown["hp"]["demo_updates"] == 5
    assert shown["ppo"]["unroll_length"] == 4000


TINY = list(runs.TINY_TRAIN)


def test_train_resume_and_eval_end_to_end(tmp_path, capsys, monkeypatch):
    out = str(tmp_path / "run")
    argv = ["train", "--out", out, "--no-progress", "--set", *TINY]
    # A Ctrl-C while the first checkpoint is written: it is finished, and the command exits with 130.
    monkeypatch.setenv(interrupts.SIGINT_AT_ENV, "checkpoint")
    assert cli.main([*argv, "run.budget_updates=2"]) == 130
    monkeypatch.delenv(interrupts.SIGINT_AT_ENV)
    captured = capsys.readouterr()
    assert captured.err.count("interrupted") == 1 and "after 1 updates" in captured.out
    assert cli.main([*argv, "run.budget_updates=2"]) == 2  # an existing run needs --resume
    assert "pass --resume" in capsys.readouterr().err
    assert cli.main([*argv, "run.budget_updates=2", "--resume"]) == 0
    text = capsys.readouterr().out
    assert "after 2 updates" in text and os.path.isfile(os.path.join(out, "eval_curve.png"))
    with open(os.path.join(out, "metrics.json")) as f:
        evals = json.load(f)["history"]["evals"]
    assert [e["update"] for e in evals] == [1, 2]
    assert all(0.0 <= e["pickup_rate"] <= 1.0 for e in evals)
    report = str(tmp_path / "eval.json")
    assert cli.main(["eval", "--checkpoint", out, "--episodes", "2", "--steps", "6", "--json", report]) == 0
    assert "seed 0: update 2" in capsys.readouterr().out
    with open(report) as f:
        assert json.load(f)["rows"][0]["update"] == 2
    # By default eval scores the run's own eval start states: it repeats the run's last eval.
    own = str(tmp_path / "own.json")
    assert cli.main(["eval", "--checkpoint", out, "--json", own]) == 0
    with open(own) as f:
        row = json.load(f)["rows"][0]
    last = [e for e in evals if e["update"] == 2 and e["seed"] == 0][0]
    for name in ("episode_return", "task_return", "episode_length", "pickup_rate"):
        assert row[name] == pytest.approx(last[name], rel=1e-6, abs=1e-7), name
    assert cli.main(["eval", "--checkpoint", str(tmp_path / "missing")]) == 2


def test_demos_export_then_import_round_trips_and_refuses_the_wrong_direction(tmp_path, capsys):
    from winjax.demos.io import load_demos

    src = os.path.join(os.path.dirname(__file__), "..", "demos", "demo_05.npz")
    h5, back = str(tmp_path / "d.hdf5"), str(tmp_path / "back.npz")
    assert cli.main(["demos", "export", src, h5]) == 0
    assert cli.main(["demos", "import", h5, "--out", back]) == 0
    a, b = load_demos(src), load_demos(back)
    assert b.num_episodes == a.num_episodes == 1
    np.testing.assert_allclose(b.episode(0)["actions"], a.episode(0)["actions"], atol=1e-6)
    capsys.readouterr()
    assert cli.main(["demos", "import", src]) == 2
    assert "already a winjax .npz" in capsys.readouterr().err
    assert cli.main(["demos", "export", h5, str(tmp_path / "x.csv")]) == 2
    assert "demos export reads a winjax .npz" in capsys.readouterr().err
    assert cli.main(["demos", "export", src, str(tmp_path / "x.npz")]) == 2
    assert not os.path.exists(tmp_path / "x.npz")


def test_bench_train_measures_and_writes_json(tmp_path, capsys):
    out = str(tmp_path / "t.json")
    argv = ["bench", "train", "--num-envs", "2", "--unroll", "2", "--minibatches", "1", "--epochs", "1"]
    argv += ["--hidden", "8", "--updates-per-call", "1", "--reps", "1", "--no-brax", "--max-steps", "20"]
    assert cli.main(argv + ["--out", out]) == 0
    with open(out) as f:
        saved = json.load(f)
    row = saved["rows"][0]
    assert row["num_envs"] == 2 and row["winjax_ppo"]["env_steps_per_s"] > 0 and row["ppo_over_rollout"] > 0
    assert saved["device_detail"]["platform"] == "cpu" and saved["config"]["ppo"]["unroll_length"] == 2
    provenance.check(saved, out)  # the one result schema
    assert "winjax PPO" in capsys.readouterr().out


def test_config_reference_is_current():
    """docs/config.md is what docs/make_config_reference.py writes from the code now."""
    import importlib.util

    path = os.path.join(os.path.dirname(__file__), "..", "docs", "make_config_reference.py")
    spec = importlib.util.spec_from_file_location("make_config_reference", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--check"]) == 0, "docs/config.md is stale: run python docs/make_config_reference.py"
    text = mod.reference()
    for name in ("max_steps", "window_mass", "demo_slot", "demo_updates", "eval_every"):
        row = next(line for line in text.splitlines() if line.startswith(f"| `{name}` |"))
        assert row.split("|")[3].strip(), f"{name} has no meaning in the reference"
