"""``winjax bench convergence`` (and ``benchmarks/convergence.py``), the command line of `winjax.experiments`:
the parser starts no JAX backend, so JAX starts only after `winjax.runtime.prepare_jax_runtime` has set its
flags."""

from __future__ import annotations

import dataclasses
import sys

from winjax.bench.provenance import RUNS_DIR
from winjax.experiments.spec import PRESETS, preset
from winjax.runtime import HelpFormatter, enable_compilation_cache

PRESET_NAMES = tuple(PRESETS)


def add_parser(sub) -> None:
    c = sub.add_parser(
        "convergence",
        help="wall-clock to convergence: M1 against M2 over seeds, demos and N, with peers",
        description="Trains every agent of a preset (settings x seeds, vmapped), reads time to threshold "
        "off fixed-criteria evals, prints a report and writes JSON and plots.",
        formatter_class=HelpFormatter,
    )
    c.add_argument("--preset", default="shaped-cpu-quick", choices=PRESET_NAMES, help="benchmark set-up")
    c.add_argument(
        "--out",
        default=RUNS_DIR,
        help="folder for JSON and plots (publishing one is a copy into benchmarks/results, see there)",
    )
    c.add_argument("--seed", type=int, default=0, help="base PRNG seed")
    c.add_argument("--seeds", type=int, default=None, help="runs per setting (default: the preset's)")
    c.add_argument(
        "--budget-updates", type=int, default=None, help="updates per agent (default: the preset's)"
    )
    c.add_argument(
        "--budget-minutes",
        type=float,
        default=None,
        help="training and eval minutes per group, compiles apart (default: the preset's); agents not at "
        "the threshold by then are censored where the group stopped, and the results are written",
    )
    c.add_argument("--max-agents", type=int, default=None, help="agents per compiled program")
    c.add_argument("--eval-every", type=int, default=None, help="updates between evaluations")
    c.add_argument(
        "--strategies",
        default=None,
        help="comma-separated demo strategies to compare, e.g. paper,recompute or a preset's variant such as "
        "recompute+dapg+reset@paced (default: the preset's)",
    )
    c.add_argument(
        "--backend",
        choices=["c", "mjx"],
        default=None,
        help="physics backend (default: the preset's); c runs a GPU preset on the CPU, shrunk with "
        "--seeds, --demos and --strategies",
    )
    c.add_argument("--impl", choices=["jax", "warp"], default=None, help="MJX implementation (GPU presets)")
    c.add_argument(
        "--demos",
        default=None,
        help="comma-separated bundled demonstration indices to run, e.g. 0,3, or none for M1 alone "
        "(default: the preset's)",
    )
    c.add_argument(
        "--demo-retime",
        type=float,
        default=None,
        help="replay the demonstrations at up to this fraction of the arm's speed limit first, e.g. 1 "
        "(winjax.demos.retime; default: the preset's, 0 = as recorded)",
    )
    c.add_argument(
        "--n-values",
        default=None,
        help="comma-separated N (updates with demonstrations) swept for every demonstration and "
        "every strategy, e.g. 20,50,100, including a curriculum the preset runs at its own N "
        "(default: the preset's); all in the same program",
    )
    c.add_argument(
        "--strategy-n",
        default=None,
        help="comma-separated STRATEGY=N: a strategy (or every variant of a composition) that runs at "
        "its own N instead of --n-values, e.g. recompute+dapg+reset=3000 beside the paper's N = 20 "
        "(applied after --n-values)",
    )
    c.add_argument(
        "--warp-graph-mode",
        default=None,
        help="who captures MJX Warp's CUDA graphs: NONE, JAX, WARP, WARP_STAGED or WARP_STAGED_EX "
        "(default: MJX's choice, WARP on a GPU; see EnvConfig.warp_graph_mode)",
    )
    c.add_argument("--pybullet-budget-s", type=float, default=None, help="PyBullet + SB3 training seconds")
    c.add_argument("--no-peers", action="store_true", help="skip brax and PyBullet")
    c.add_argument("--no-solo", action="store_true", help="skip the single-agent timing")
    c.add_argument(
        "--solo-only",
        action="store_true",
        help="only the single-agent timing (one M1 agent, compile and kernel build apart), written to "
        "convergence_<preset>_solo.json",
    )
    c.add_argument(
        "--with-brax",
        action="store_true",
        help="with --solo-only: brax's PPO next, on the lone agent's learner and env, compared with it "
        "(convergence_<preset>_solo_brax.json)",
    )
    c.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="change one setting of the preset's env, learner or hyperparameters, e.g. "
        "env.action_scale=4 or hp.policy_lr=3e-4 (repeatable; checked as `winjax train --set` checks it)",
    )
    c.add_argument("--no-progress", action="store_true", help="no progress bars")
    c.add_argument(
        "--merge",
        nargs="+",
        metavar="JSON",
        default=None,
        help="runs nothing: pools the result files of several runs of one preset (e.g. its strategies "
        "split over several processes) into one analysis, report and plots under --out",
    )
    c.add_argument(
        "--report",
        metavar="JSON",
        default=None,
        help="runs nothing: prints the report of a results file (a partial one of a cut run too)",
    )
    c.set_defaults(fn=cmd_convergence)


def _at_least(name: str, value, low):
    if value is not None and value < low:
        raise ValueError(f"--{name} must be >= {low}, got {value}")
    return value


def _distinct_ints(flag: str, text: str, p, valid, what: str, noun: str, runs_demos: bool) -> tuple[int, ...]:
    """A comma-separated flag value as distinct ints, each ``valid`` (else "is not ``what``"); refused
    where the preset runs no demonstrations (``runs_demos`` false)."""
    out = []
    for part in (x.strip() for x in text.split(",") if x.strip()):
        if not part.isdigit() or not valid(int(part)):
            raise ValueError(f"--{flag}: {part!r} is not {what}")
        out.append(int(part))
    if not out or len(set(out)) != len(out):
        raise ValueError(f"--{flag} must name distinct {noun}, got {text!r}")
    if not runs_demos:
        raise ValueError(f"--{flag}: preset {p.name!r} runs no demonstrations")
    return tuple(out)


def _demo_indices(text: str, p) -> tuple[int, ...]:
    from winjax.demos.bundled import bundled_paths

    if text.strip().lower() == "none":  # M1 alone, e.g. on an env the demonstrations were not recorded in
        return ()

    count = len(bundled_paths(verify=False))
    what = f"a bundled demonstration index (0..{count - 1})"
    return _distinct_ints("demos", text, p, lambda i: i < count, what, "indices", bool(p.n_values))


def _n_values(text: str, p) -> tuple[int, ...]:
    what = "a whole number of updates >= 1"
    return _distinct_ints("n-values", text, p, lambda n: n >= 1, what, "values", bool(p.demos))


def _strategy_n(text: str, strategies: tuple[str, ...], p) -> tuple[tuple[str, int], ...]:
    """``--strategy-n`` as ``(strategy, N)`` pairs, each naming one of ``strategies`` or the
    composition of one (``recompute+dapg+reset`` for ``recompute+dapg+reset@retimed``)."""
    known = set(strategies) | {p.composition(st) for st in strategies}
    out: dict[str, int] = {}
    for part in (x.strip() for x in text.split(",") if x.strip()):
        name, eq, n = (x.strip() for x in part.rpartition("="))
        if not eq or not name:
            raise ValueError(f"--strategy-n: {part!r} is not STRATEGY=N")
        if name not in known:
            raise ValueError(
                f"--strategy-n: {name!r} is not a strategy this run compares (it has {', '.join(sorted(known))})"
            )
        if not n.isdigit() or int(n) < 1:
            raise ValueError(f"--strategy-n: {part!r}: N must be a whole number of updates >= 1, got {n!r}")
        if name in out:
            raise ValueError(f"--strategy-n names {name!r} twice, got {text!r}")
        out[name] = int(n)
    if not out:
        raise ValueError(f"--strategy-n must name at least one STRATEGY=N, got {text!r}")
    if not p.demos:
        raise ValueError(f"--strategy-n: preset {p.name!r} runs no demonstrations")
    return tuple(out.items())


def _overridden(p, overrides) -> dict:
    """The preset's env, ppo and hp with ``--set`` overrides applied (`winjax.ppo.presets.apply_overrides`)."""
    from winjax.ppo import presets as training

    for item in overrides:
        if item.split(".", 1)[0].strip() == "run":
            raise ValueError(f"--set {item}: a benchmark's run settings are its criteria and budget flags")
    base = training.Preset(p.name, p.description, p.env, p.ppo, p.hp, training.RunConfig())
    done = training.apply_overrides(base, overrides)
    return {"env": done.env, "ppo": done.ppo, "hp": done.hp}


def _check_variants_leave(p, strategies, overrides) -> None:
    """Refuses ``--set hp.X`` where a strategy's variant sets X itself: the variant's value would win
    for its agents, and the flag would change nothing there."""
    for item in overrides:
        section, _, rest = item.partition(".")
        if section.strip() != "hp":
            continue
        field = rest.partition("=")[0].strip()
        for st in strategies:
            own = p.hp_changes(st)
            if field in own:
                raise ValueError(
                    f"--set {item}: the variant of {st} sets {field} itself (to {own[field]:g}), which its "
                    "agents would keep; choose a variant without it, or a strategy without a variant"
                )


def resolve(args):
    """The preset with the command line's changes (each checked, naming the flag)."""
    p = preset(args.preset)
    changes = {}
    if _at_least("seeds", args.seeds, 1) is not None:
        changes["seeds"] = args.seeds
    if _at_least("budget-updates", args.budget_updates, 1) is not None:
        changes["budget_updates"] = args.budget_updates
        changes["ppo"] = dataclasses.replace(p.ppo, num_updates=args.budget_updates)
    if args.budget_minutes is not None:
        if not args.budget_minutes > 0:
            raise ValueError(f"--budget-minutes must be > 0, got {args.budget_minutes}")
        changes["budget_minutes"] = args.budget_minutes
    if _at_least("max-agents", args.max_agents, 1) is not None:
        changes["max_agents"] = args.max_agents
    if _at_least("eval-every", args.eval_every, 1) is not None:
        changes["criteria"] = dataclasses.replace(p.criteria, eval_every=args.eval_every)
    if args.backend is not None:
        changes["env"] = dataclasses.replace(p.env, backend=args.backend)
    if args.impl is not None:
        changes["env"] = dataclasses.replace(changes.get("env", p.env), mjx_impl=args.impl)
    if args.demos is not None:
        changes["demos"] = _demo_indices(args.demos, p)
    if args.n_values is not None:
        changes["n_values"] = _n_values(args.n_values, p)
        changes["strategy_n"] = ()  # the N asked for, not a curriculum's own, for every strategy
    if args.demo_retime is not None:
        if not 0 <= args.demo_retime <= 1:
            raise ValueError(f"--demo-retime must be in [0, 1], got {args.demo_retime}")
        changes["demo_retime"] = args.demo_retime
    if args.warp_graph_mode is not None:
        changes["env"] = dataclasses.replace(changes.get("env", p.env), warp_graph_mode=args.warp_graph_mode)
    if _at_least("pybullet-budget-s", args.pybullet_budget_s, 0) is not None:
        changes["pybullet_budget_s"] = args.pybullet_budget_s or None
    if args.strategies is not None:
        from winjax.ppo.demo import check_strategies

        names = tuple(x.strip() for x in args.strategies.split(",") if x.strip())
        if not names:
            raise ValueError("--strategies must name at least one strategy")
        for name in names:  # raises naming the unknown or clashing part
            check_strategies(dataclasses.replace(p.ppo, demo_strategy=p.composition(name)).demo_strategies)
        changes["strategies"] = names
    if args.strategy_n is not None:
        resolved = dataclasses.replace(p, **changes)
        changes["strategy_n"] = _strategy_n(args.strategy_n, resolved.strategies, resolved)
    if args.overrides:
        changes.update(_overridden(dataclasses.replace(p, **changes), args.overrides))
        # After the parser's checks, so a malformed or unknown setting gets their message.
        _check_variants_leave(p, changes.get("strategies", p.strategies), args.overrides)
    if args.with_brax and not args.solo_only:
        raise ValueError("--with-brax goes with --solo-only (the full run has brax unless --no-peers)")
    if args.no_solo:
        if args.solo_only:
            raise ValueError("--no-solo and --solo-only contradict each other")
        changes["solo"] = False
    return dataclasses.replace(p, **changes)


def cmd_convergence(args) -> int:
    from winjax.experiments import merge_results, report_file, run_experiment, run_solo_only

    def log(line: str) -> None:
        # Progress lines to stderr; the report to stdout.
        print(
            line,
            file=sys.stderr if line.startswith(("winjax:", "brax:", "pybullet", "sb3")) else sys.stdout,
            flush=True,
        )

    if args.merge:
        merge_results(args.merge, args.out, log)
        return 0
    if args.report:
        log(report_file(args.report))
        return 0
    p = resolve(args)
    enable_compilation_cache()  # $WINJAX_JAX_CACHE, default ~/.cache/winjax/jax
    if args.solo_only:
        progress = not args.no_progress
        run_solo_only(p, args.out, seed=args.seed, progress=progress, log=log, brax=args.with_brax)
        return 0
    run_experiment(
        p, args.out, seed=args.seed, progress=not args.no_progress, peers=not args.no_peers, log=log
    )
    return 0
