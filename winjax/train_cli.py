"""``winjax train``, ``winjax eval`` and ``winjax export``: the sub-commands' parsers and handlers (registered by `winjax.cli`).

Nothing here imports JAX at module level: `winjax.cli.main` sets up the process before JAX starts.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys


def add_parsers(sub) -> None:
    """Adds the ``train``, ``eval`` and ``export`` sub-parsers to ``sub`` (an ``add_subparsers`` result)."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    t = sub.add_parser(
        "train",
        help="train PPO (optionally with demonstrations, mode M2)",
        formatter_class=fmt,
        description=(
            "Train PPO on the window task. Presets: quick (a 2-core CPU: C MuJoCo, 64 envs, "
            "under 10 minutes), paper (the paper's batch shape: one env, 4000 steps per update), gpu "
            "(4096 MJX envs). Settings the preset fixes can be changed with --set section.field=value, "
            "sections env (EnvConfig, env.scene.* for SceneConfig), ppo (PPOConfig), hp (HParams) and "
            "run (the driver); --show prints them all."
        ),
    )
    t.add_argument("--preset", choices=("quick", "paper", "gpu"), default="quick", help="base settings")
    t.add_argument("--out", default=None, help="output directory; None: out/train-<preset>")
    t.add_argument(
        "--demos",
        default=None,
        help="demonstrations (mode M2): a .npz file or a folder of them (demos/), checked and replayed by "
        "the validator first (winjax demos check)",
    )
    t.add_argument(
        "--allow-unvalidated",
        action="store_true",
        help="train on demonstrations without the validator's replay (and on files of DemoSet rows)",
    )
    t.add_argument(
        "--demo-updates",
        type=int,
        default=None,
        help="N, updates with demos; None: the preset's hp.demo_updates",
    )
    t.add_argument(
        "--seeds", type=int, default=None, help="seeds trained at once; None: the preset's run.seeds"
    )
    t.add_argument("--seed", type=int, default=None, help="base seed; None: the preset's run.seed")
    t.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    t.add_argument(
        "--set",
        dest="overrides",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=VALUE",
        help="overrides, e.g. ppo.num_envs=128 env.max_steps=500 hp.policy_lr=1e-4",
    )
    t.add_argument("--show", action="store_true", help="print the resolved settings and exit")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument(
        "--compilation-cache",
        default=None,
        metavar="DIR",
        help="JAX's persistent compilation cache, so a second run skips most of its compile; 'none' "
        "turns it off; None: $WINJAX_JAX_CACHE, else ~/.cache/winjax/jax",
    )
    t.set_defaults(fn=cmd_train)

    e = sub.add_parser("eval", help="evaluate a checkpoint's deterministic policy", formatter_class=fmt)
    e.add_argument("--checkpoint", required=True, help="a run's --out directory (or its checkpoints/)")
    e.add_argument(
        "--episodes", type=int, default=None, help="eval start states; None: the run's own eval starts"
    )
    e.add_argument("--steps", type=int, default=None, help="eval horizon; None: the env's max_steps")
    e.add_argument(
        "--seed", type=int, default=None, help="seed of fresh eval start states; None: the run's own starts"
    )
    e.add_argument("--step", type=int, default=None, help="checkpoint step; None: the latest")
    e.add_argument("--json", default=None, help="also write the results to this JSON file")
    e.set_defaults(fn=cmd_eval)

    x = sub.add_parser(
        "export",
        help="write a checkpoint's deterministic policy as ONNX and as a NumPy function",
        formatter_class=fmt,
        description=(
            "Write policy.onnx (input obs float32 [batch, obs], the raw observation; output action float32 "
            "[batch, act] in [-1, 1]), policy.npz with policy.py (the same function in NumPy alone) and "
            "policy.json (env, sizes, step, seed). ONNX needs the 'export' extra."
        ),
    )
    x.add_argument("--checkpoint", required=True, help="a run's --out directory (or its checkpoints/)")
    x.add_argument("--out", default=None, help="folder to write; None: export/ in the run's directory")
    x.add_argument("--seed", type=int, default=0, help="which of the checkpoint's seeds")
    x.add_argument("--step", type=int, default=None, help="checkpoint step; None: the latest")
    x.add_argument(
        "--check",
        action="store_true",
        help="first compare ONNX Runtime and NumPy with the JAX policy on 1,000 observations (exit 1 "
        "and write nothing above 1e-5)",
    )
    x.add_argument("--force", action="store_true", help="replace the --out folder if it exists")
    x.set_defaults(fn=cmd_export)


def resolve_preset(args):
    """The preset with ``--set`` overrides and the dedicated flags applied."""
    from winjax.ppo.presets import apply_overrides, preset

    overrides = list(args.overrides)
    if not args.demos:
        # M1 has no use for a demo slot; dropping it lets small --set ppo.num_envs values validate.
        overrides.insert(0, "ppo.demo_slot=0")
    p = apply_overrides(preset(args.preset), overrides)
    run = p.run
    if args.seeds is not None:
        run = dataclasses.replace(run, seeds=args.seeds)
    if args.seed is not None:
        run = dataclasses.replace(run, seed=args.seed)
    hp = p.hp
    if args.demo_updates is not None:
        if args.demo_updates < 0:
            raise ValueError(f"--demo-updates must be >= 0, got {args.demo_updates}")
        import jax.numpy as jnp

        hp = hp.replace(demo_updates=jnp.asarray(args.demo_updates, jnp.int32))
    return dataclasses.replace(p, run=run, hp=hp)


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


def cmd_train(args) -> int:
    from winjax import interrupts

    interrupts.point("startup")
    p = resolve_preset(args)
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
    from winjax.ppo.driver import train
    from winjax.ppo.presets import describe
    from winjax.runtime import enable_compilation_cache

    enable_compilation_cache(args.compilation_cache)

    env = make_env(p.env)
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


def cmd_eval(args) -> int:
    import jax
    import numpy as np

    from winjax.ppo.checkpoint import load_checkpoint
    from winjax.ppo.evaluation import evaluate_seeds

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


def cmd_export(args) -> int:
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
