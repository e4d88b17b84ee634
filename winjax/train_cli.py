"""``winjax train``, ``eval`` and ``export``: their options (tyro, over the config dataclasses) and handlers.

Nothing here imports JAX at module level: `winjax.cli.main` sets up the process before JAX starts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from typing import Annotated, Literal

import numpy as np
import tyro


# The commands' own options. The config sections (``--env.*``, ``--ppo.*``, ``--hp.*``, ``--run.*``)
# are the dataclasses' fields, added by `train_options_type` with the chosen preset's values as their
# defaults and their docstrings as help; nothing here restates a config default.
@dataclasses.dataclass(frozen=True)
class TrainCommand:
    preset: Literal["quick", "paper", "gpu"] = "quick"
    """base settings: quick (2-core CPU, C MuJoCo), paper (the paper's batch shape) or gpu (4096 MJX envs)"""
    out: str | None = None
    """output directory; None: out/train-<preset>"""
    demos: str | None = None
    """demonstrations (mode M2): a .npz file or a folder of them, checked as winjax demos check does"""
    allow_unvalidated: bool = False
    """train on demonstrations without the validator's replay (and on files of DemoSet rows)"""
    demo_updates: int | None = None
    """N, updates with demos (the same as --hp.demo-updates); None: the preset's"""
    seeds: int | None = None
    """seeds trained at once (the same as --run.seeds); None: the preset's"""
    seed: int | None = None
    """base seed (the same as --run.seed); None: the preset's"""
    resume: bool = False
    """continue the checkpoint in --out"""
    set: tuple[str, ...] = ()
    """overrides as section.field=value, applied after the flags, e.g. ppo.num_envs=128 hp.gamma=0.9"""
    show: bool = False
    """print the resolved settings and exit"""
    no_progress: bool = False
    """no progress bar"""
    compilation_cache: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """JAX's compilation cache ('none': off); None: $WINJAX_JAX_CACHE, else ~/.cache/winjax/jax"""


@dataclasses.dataclass(frozen=True)
class EvalCommand:
    checkpoint: str
    """a run's --out directory (or its checkpoints/)"""
    episodes: int | None = None
    """eval start states; None: the run's own eval starts"""
    steps: int | None = None
    """eval horizon; None: the env's max_steps"""
    seed: int | None = None
    """seed of fresh eval start states; None: the run's own starts"""
    step: int | None = None
    """checkpoint step; None: the latest"""
    json: str | None = None
    """also write the results to this JSON file"""


@dataclasses.dataclass(frozen=True)
class ExportCommand:
    checkpoint: str
    """a run's --out directory (or its checkpoints/)"""
    out: str | None = None
    """folder to write; None: export/ in the run's directory"""
    seed: int = 0
    """which of the checkpoint's seeds"""
    step: int | None = None
    """checkpoint step; None: the latest"""
    check: bool = False
    """first compare ONNX and NumPy with the JAX policy on 1,000 observations (above 1e-5: exit 1)"""
    force: bool = False
    """replace the --out folder if it exists"""


EXPORT_DESCRIPTION = (
    "Write a checkpoint's deterministic policy as ONNX and as a NumPy function: policy.onnx (input obs "
    "float32 [batch, obs], the raw observation; output action float32 [batch, act] in [-1, 1]), policy.npz "
    "with policy.py (the same function in NumPy alone) and policy.json (env, sizes, step, seed). ONNX "
    "needs the 'export' extra."
)
TRAIN_DESCRIPTION = (
    "Train PPO on the window task (optionally with demonstrations: mode M2). Every flag's default is the "
    "preset's: --preset paper --help shows the paper preset's."
)
EVAL_DESCRIPTION = "Evaluate a checkpoint's deterministic policy."


def _hparams_type(hp):
    """A dataclass of `HParams`' flat fields with ``hp``'s values as defaults, for the command line."""
    from winjax.ppo.hparams import hparam_docs, hparam_rules

    docs = hparam_docs()
    fields = []
    for name, rule in hparam_rules().items():
        kind = int if rule.integer else float
        # The float32 value's shortest decimal: 0.99, not 0.9900000095367432 (the same float32).
        value = kind(np.format_float_positional(np.asarray(getattr(hp, name))[()], trim="-"))
        fields.append(
            (name, Annotated[kind, tyro.conf.arg(help=docs[name])], dataclasses.field(default=value))
        )
    return dataclasses.make_dataclass("HParamsFlags", fields, frozen=True)


def train_options_type(p):
    """The ``winjax train`` options: `TrainCommand` and the sections of preset ``p``, its values the
    defaults. Booleans of the sections take a value (``--ppo.normalize-obs False``), as ``--set`` does."""
    from winjax.env.config import EnvConfig
    from winjax.ppo.config import PPOConfig
    from winjax.ppo.run_config import RunConfig

    section = tyro.conf.FlagConversionOff
    hp_type = _hparams_type(p.hp)
    return dataclasses.make_dataclass(
        "TrainOptions",
        [
            ("env", Annotated[EnvConfig, section], dataclasses.field(default=p.env)),
            ("ppo", Annotated[PPOConfig, section], dataclasses.field(default=p.ppo)),
            ("hp", Annotated[hp_type, section], dataclasses.field(default=hp_type())),
            ("run", Annotated[RunConfig, section], dataclasses.field(default=p.run)),
        ],
        bases=(TrainCommand,),
        frozen=True,
    )


def _first_pass(argv):
    """``--preset`` and ``--demos`` alone: they choose the defaults every other flag shows."""
    first = argparse.ArgumentParser(add_help=False)
    first.add_argument("--preset", default=TrainCommand.preset)
    first.add_argument("--demos", default=None)
    known, _ = first.parse_known_args(argv)
    return known


def parse_train(argv):
    """``(options, preset)``: ``winjax train``'s arguments, and the preset they resolve to (the flags,
    then ``--set`` and the dedicated flags applied)."""
    from winjax.ppo.presets import PRESETS, apply_overrides, preset

    known = _first_pass(argv)
    # An unknown name is tyro's to report (the --preset choices); the defaults shown meanwhile are quick's.
    p = preset(known.preset if known.preset in PRESETS else TrainCommand.preset)
    if not known.demos:
        # M1 has no use for a demo slot; dropping it lets small --ppo.num-envs values validate.
        p = dataclasses.replace(p, ppo=dataclasses.replace(p.ppo, demo_slot=0))
    opts = _cli(train_options_type(p), argv, "winjax train", TRAIN_DESCRIPTION)
    hp = p.hp.replace(**dataclasses.asdict(opts.hp))
    p = dataclasses.replace(p, env=opts.env, ppo=opts.ppo, hp=hp, run=opts.run)
    p = apply_overrides(p, opts.set)
    run = p.run
    if opts.seeds is not None:
        run = dataclasses.replace(run, seeds=opts.seeds)
    if opts.seed is not None:
        run = dataclasses.replace(run, seed=opts.seed)
    hp = p.hp
    if opts.demo_updates is not None:
        hp = hp.replace(demo_updates=opts.demo_updates)  # checked by HParams' own rules
    return opts, dataclasses.replace(p, run=run, hp=hp)


def parse_eval(argv) -> EvalCommand:
    return _cli(EvalCommand, argv, "winjax eval", EVAL_DESCRIPTION)


_STYLE = (tyro.conf.FlagCreatePairsOff,)


def _cli(cls, argv, prog: str, description: str):
    """``tyro.cli``, its parse errors turned into the one line every winjax command gives (a ValueError):
    tyro draws them as a box for a terminal, which a log or a CI run reads as noise."""
    import contextlib
    import io

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return tyro.cli(cls, args=argv, prog=prog, description=description, config=_STYLE)
    except SystemExit as e:
        if not e.code:
            raise  # --help
        raise ValueError(_one_line(err.getvalue())) from None


def _one_line(text: str) -> str:
    # A box of rich's (drawn with line characters for a terminal, ASCII for a pipe): a title row, then
    # blocks split by rule rows; the first block is the message.
    rows = [r.strip("│|╭╮╰╯+ \t") for r in text.splitlines()]
    rows = [r for r in rows if r]
    rule = lambda r: set(r) <= set("─-=═")  # noqa: E731
    if len(rows) > 1 and not rule(rows[0]) and ("───" in rows[0] or rule(rows[1])):
        rows = rows[1:]  # the title
    blocks, block = [], []
    for row in rows + ["-"]:
        if rule(row):
            if block:
                blocks.append(" ".join(block))
            block = []
        else:
            block.append(row)
    if not blocks:
        return " ".join(text.split())
    message = blocks[0].removeprefix("Error parsing ")
    if len(blocks) > 1 and blocks[1].startswith("Perhaps you meant:"):
        message += f" (did you mean {blocks[1].split()[3]}?)"
    return message


def load_demo_set(path: str, env, config, hp):
    """Deprecated: `winjax.load_demos` (``winjax.demos.loading.load_demos``), which this calls."""
    import warnings

    from winjax.demos.loading import load_demos

    warnings.warn(
        "winjax.train_cli.load_demo_set is deprecated: use winjax.load_demos",
        DeprecationWarning,
        stacklevel=2,
    )
    return load_demos(path, env, config, hp)


def cmd_train(argv) -> int:
    from winjax import interrupts

    interrupts.catch_start_up()
    interrupts.point("startup")
    args, p = parse_train(argv)
    out = args.out or os.path.join("out", f"train-{p.name}")
    if args.show:
        from winjax.ppo.checkpoint import hparams_to_json

        print(
            json.dumps(
                {
                    "env": dataclasses.asdict(p.env),
                    "ppo": dataclasses.asdict(p.ppo),
                    "hp": hparams_to_json(p.hp),
                    "run": dataclasses.asdict(p.run),
                    "out": out,
                },
                indent=1,
                default=str,
            )
        )
        return 0

    import jax

    from winjax.env import make_env
    from winjax.env.config import warp_sized_for
    from winjax.ppo.driver import train
    from winjax.ppo.presets import describe
    from winjax.runtime import enable_compilation_cache

    enable_compilation_cache(args.compilation_cache)

    env = make_env(warp_sized_for(p.env, p.run.worlds(p.ppo.num_envs)))
    demos = None
    if args.demos:
        from winjax.demos.loading import load_demos

        if p.ppo.demo_slot == 0:
            raise ValueError("--demos needs a demo slot: add --set ppo.demo_slot=ROWS")
        # Before train() makes the output folder: bad demonstrations leave nothing behind.
        demos = load_demos(args.demos, env, p.ppo, p.hp, allow_unvalidated=args.allow_unvalidated)
    else:
        # M1: no demos, so N has no effect; recorded as 0 so that the checkpoint says what ran.
        p = dataclasses.replace(p, hp=p.hp.replace(demo_updates=jax.numpy.zeros((), "int32")))
    r = p.run
    mode = "M2" if demos is not None else "M1"
    print(
        f"winjax: {describe(p)}, {mode}, {r.seeds} seed(s), backend {env.backend} -> {out}", file=sys.stderr
    )
    result = train(env, p.ppo, p.hp, r, demos, out_dir=out, resume=args.resume, progress=not args.no_progress)
    _print_summary(result)
    return 0 if result.stop_reason != "interrupted" else 130


def _print_summary(result) -> None:
    import numpy as np

    from winjax.ppo.records import PLOT_PNG

    evals = result.evals
    timing = result.history["timing"]
    if not timing:
        print(f"winjax: stopped ({result.stop_reason}) before the first update")
        return
    rate = np.mean([t["env_steps_per_s"] for t in timing[1:] or timing])
    print(
        f"winjax: stopped ({result.stop_reason}) after {result.updates} updates, {result.env_steps:,} env "
        f"steps per seed; {rate:,.0f} env steps/s (learning included); compile {result.compile_s:.1f}s"
    )
    if evals:
        first = [e for e in evals if e["update"] == evals[0]["update"]]
        last = result.final_eval()

        def fmt(rows):
            m = lambda k: np.mean([r[k] for r in rows if r[k] is not None] or [np.nan])  # noqa: E731
            return (
                f"return {m('episode_return'):.3f}  success {m('success_rate'):.2f}  pickup "
                f"{m('pickup_rate'):.2f}  collision {m('collision_rate'):.2f}  length {m('episode_length'):.0f}"
            )

        print(f"  first eval (update {first[0]['update']}): {fmt(first)}")
        print(f"  last eval  (update {last[0]['update']}): {fmt(last)}")
        rated = [e for e in evals if np.isfinite(e["pickup_rate"] or np.nan)]
        if rated:
            top = max(e["pickup_rate"] for e in rated)
            reached = min((e for e in rated if e["pickup_rate"] == top), key=lambda e: e["update"])
            print(f"  pickup rate {top:.2f} first at update {reached['update']} (seed {reached['seed']})")
            best = max(rated, key=lambda e: (e["success_rate"] or 0.0, e["pickup_rate"]))
            print(
                f"  best success rate {best['success_rate'] or 0.0:.2f} at update {best['update']} "
                f"(seed {best['seed']})"
            )
    if result.out_dir:
        print(f"  records, checkpoints and {PLOT_PNG} in {result.out_dir}")


def cmd_eval(argv) -> int:
    import jax
    import numpy as np

    from winjax.ppo.checkpoint import load_checkpoint
    from winjax.ppo.evaluation import evaluate_seeds

    args = parse_eval(argv)
    ck = load_checkpoint(args.checkpoint, args.step)
    env = ck.make_env()
    ppo = ck.ppo(env)
    steps = int(env.config.max_steps) if args.steps is None else args.steps
    if (args.episodes is not None and args.episodes < 1) or steps < 1:
        raise ValueError("--episodes and --steps must be >= 1")
    keys = ck.eval_keys
    if keys is None or args.seed is not None or (args.episodes not in (None, keys.shape[0])):
        # Fresh starts: asked for, or the checkpoint predates recorded eval starts.
        keys = jax.random.split(jax.random.key(1234 if args.seed is None else args.seed), args.episodes or 32)
    episodes = int(keys.shape[0])
    # The driver's eval program, keys as an argument: the same computation hits the compilation cache.
    run = jax.jit(lambda learner, k: evaluate_seeds(ppo, learner, k, steps))
    ev = jax.device_get(run(ck.learner, keys))
    rows = []
    for s in range(ck.seeds):
        row = {"seed": s, "update": ck.step}
        row.update({k: float(np.asarray(v)[s]) for k, v in vars(ev).items()})
        rows.append(row)
        print(
            f"seed {s}: update {ck.step}  return {row['episode_return']:.3f}  success {row['success_rate']:.2f}  "
            f"pickup {row['pickup_rate']:.2f}  collision {row['collision_rate']:.2f}  "
            f"length {row['episode_length']:.0f}  ({episodes} episodes x {steps} steps)"
        )
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(
                {"checkpoint": ck.path, "episodes": episodes, "steps": steps, "rows": rows}, f, indent=1
            )
    return 0


def cmd_export(argv) -> int:
    args = _cli(ExportCommand, argv, "winjax export", EXPORT_DESCRIPTION)
    from winjax.ppo.checkpoint import CHECKPOINT_SUBDIR, load_checkpoint, resolve_checkpoint_dir
    from winjax.ppo.export import TOLERANCE, CheckFailed, export_policy

    directory = resolve_checkpoint_dir(args.checkpoint)
    out = args.out
    if out is None:
        run_dir = (
            os.path.dirname(directory) if os.path.basename(directory) == CHECKPOINT_SUBDIR else directory
        )
        out = os.path.join(run_dir, "export")
    ck = load_checkpoint(directory, args.step)
    try:
        result = export_policy(ck, out, seed=args.seed, check=args.check, force=args.force)
    except ImportError as e:
        print(f"winjax: error: {e}", file=sys.stderr)
        return 2
    except CheckFailed as e:
        print(f"winjax: export check failed: {e}", file=sys.stderr)
        return 1
    m = result.meta
    shapes = f"{m['input']['name']} {m['input']['shape']} -> {m['output']['name']} {m['output']['shape']}"
    print(
        f"wrote {result.path}: policy.onnx, policy.npz + policy.py, policy.json (seed {args.seed}, update "
        f"{ck.step}; {shapes})"
    )
    if result.errors is not None:
        errors = ", ".join(f"{name} {e:.1e}" for name, e in result.errors.items())
        n = m["check"]["observations"]
        print(
            f"  check: max abs error against the JAX policy {errors} (at most {TOLERANCE:g}), {n:,} observations"
        )
    return 0
