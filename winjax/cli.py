"""The ``winjax`` command line. Environment variables are set here, in ``main``, never on import."""

from __future__ import annotations

import argparse
import os
import sys

from winjax.runtime import HelpFormatter


def check_options(args, names: str) -> None:
    """Each option of ``names`` (space-separated ``dest`` names) must be a count >= 1, or a list of them."""
    from winjax.checks import COUNT, Rule, check

    for name in names.split():
        value = getattr(args, name)
        rule = Rule(integer=True, low=1, shape=(None,)) if isinstance(value, list) else COUNT
        check("--" + name.replace("_", "-"), value, rule)


def cmd_render(args) -> int:
    check_options(args, "height width")
    import imageio.v2 as imageio
    import jax
    import numpy as np

    from winjax.env import EnvConfig, make_env
    from winjax.viz import Renderer

    env = make_env(EnvConfig(backend="c"))
    state = env.reset(jax.random.key(args.seed))
    with Renderer(env, args.height, args.width) as r:
        frames = [r.frame(state, cam) for cam in args.cameras]
    os.makedirs(os.path.dirname(os.path.abspath(args.out)) or ".", exist_ok=True)
    imageio.imwrite(args.out, np.concatenate(frames, axis=1))
    print(f"wrote {args.out} ({', '.join(args.cameras)})")
    return 0


def cmd_bench_env(args) -> int:
    check_options(args, "batch steps reps contacts_per_env")
    from winjax.bench import env_throughput

    env_throughput.run(args)
    return 0


def cmd_bench_train(args) -> int:
    check_options(
        args, "num_envs unroll minibatches epochs hidden updates_per_call max_steps reps contacts_per_env"
    )
    from winjax.bench import train_throughput

    train_throughput.run(args)
    return 0


def cmd_bench_publish(args) -> int:
    from winjax.bench.provenance import publish

    entry = publish(args.result, args.id, folder=args.folder, replace=args.replace)
    plots = f" and {len(entry['plots'])} plots" if entry.get("plots") else ""
    print(f"published {args.result} as {args.folder}/{entry['file']}{plots}; cite it from docs/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="winjax",
        description="Train a KUKA iiwa to pick up and install a window.",
        formatter_class=HelpFormatter,
    )
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser(
        "render",
        help="render the construction site to a PNG",
        formatter_class=HelpFormatter,
    )
    r.add_argument("--out", default="out/scene.png", help="PNG to write (cameras side by side)")
    r.add_argument("--cameras", nargs="+", default=["overview", "closeup"], help="named cameras of the scene")
    r.add_argument("--height", type=int, default=480, help="pixels per camera")
    r.add_argument("--width", type=int, default=640, help="pixels per camera")
    r.add_argument("--seed", type=int, default=0, help="the start state drawn (env.reset key)")
    r.set_defaults(fn=cmd_render)

    b = sub.add_parser("bench", help="benchmarks", formatter_class=HelpFormatter)
    bsub = b.add_subparsers(dest="bench", required=True)
    from winjax.bench import env_throughput, train_throughput

    be = bsub.add_parser("env", help="environment steps/s against batch size", formatter_class=HelpFormatter)
    env_throughput.add_arguments(be).set_defaults(fn=cmd_bench_env)

    bt = bsub.add_parser(
        "train",
        help="PPO env steps/s, learning included, against the rollout alone and brax's PPO",
        formatter_class=HelpFormatter,
    )
    train_throughput.add_arguments(bt).set_defaults(fn=cmd_bench_train)

    from winjax.bench.provenance import RESULTS_DIR

    bp = bsub.add_parser(
        "publish",
        help="copy a result (and its plots) into benchmarks/results and list it in the index",
        formatter_class=HelpFormatter,
    )
    bp.add_argument("result", help="a result JSON a benchmark wrote (under runs/ by default)")
    bp.add_argument("id", help="the published name: lower-case words joined by '_', e.g. full_shaped_h100")
    bp.add_argument("--folder", default=RESULTS_DIR, help="where published results live")
    bp.add_argument("--replace", action="store_true", help="supersede a result already published as id")
    bp.set_defaults(fn=cmd_bench_publish)

    from winjax.bench.cli import add_parser as add_convergence_subcommand

    add_convergence_subcommand(bsub)

    from winjax.demos.cli import add_demos_subcommands
    from winjax.web.cli import add_view_parser, add_web_record_options, cmd_record_web

    add_demos_subcommands(sub, record_web=(add_web_record_options, cmd_record_web))
    add_view_parser(sub)

    from winjax.train_cli import EVAL_DESCRIPTION, EXPORT_DESCRIPTION, TRAIN_DESCRIPTION

    # Listed here for the overview; their options are tyro's, over the config dataclasses (`main`).
    described = (("train", TRAIN_DESCRIPTION), ("eval", EVAL_DESCRIPTION), ("export", EXPORT_DESCRIPTION))
    for name, text in described:
        sub.add_parser(
            name,
            help=_summary(text),
            add_help=False,
            formatter_class=HelpFormatter,
        )
    return p


TYRO_COMMANDS = ("train", "eval", "export")


def _summary(description: str) -> str:
    first = description.split(" (")[0].split(":")[0].rstrip(".")
    return first[0].lower() + first[1:]


def main(argv=None) -> int:
    """Runs one command: 0 on success, 2 for bad input (one line on stderr), 130 after a Ctrl-C."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        if argv and argv[0] in TYRO_COMMANDS:
            from winjax import train_cli

            fn, args = getattr(train_cli, "cmd_" + argv[0]), argv[1:]
        else:
            parsed = build_parser().parse_args(argv)
            fn, args = parsed.fn, parsed
        from winjax.runtime import prepare_jax_runtime

        prepare_jax_runtime()
        try:
            return fn(args)
        except (ValueError, FileNotFoundError) as e:
            print(f"winjax: error: {e}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        # Before a training loop has started (imports, env and demo loading), or a second Ctrl-C that
        # aborted one: its newest complete checkpoint stays, and --resume continues from it.
        print("\nwinjax: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
