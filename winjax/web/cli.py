"""The web pages' commands: ``winjax demos record --web`` and ``winjax view`` (viser is imported late, so
the command line works without the ``web`` extra until a page is asked for)."""

from __future__ import annotations

import argparse
import os

from winjax.runtime import HelpFormatter

WEB_OUT = os.path.join("demos", "web")


def _need_viser() -> None:
    """The missing extra as the command line's one-line error (``winjax.cli.main`` reports ValueError)."""
    from winjax.web.server import import_viser

    try:
        import_viser()
    except ImportError as e:
        raise ValueError(str(e)) from None


def add_web_record_options(p: argparse.ArgumentParser) -> None:
    """The ``--web`` options of ``winjax demos record``."""
    p.add_argument("--web", action="store_true", help="record in a browser page (needs the 'web' extra)")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="--web: the address to serve on; anything but loopback is reachable by others (no authentication)",
    )
    p.add_argument("--port", type=int, default=8080, help="--web: the port to serve on")
    p.add_argument(
        "--discard-on-disconnect",
        action="store_true",
        help="--web: a recording whose browser disconnects is discarded (default: paused; the page can change it)",
    )


def cmd_record_web(args) -> int:
    """``winjax demos record --web``: serves the recorder page; saved files go to ``--out`` (a folder)."""
    from winjax.demos.bundled import bundled_env_config
    from winjax.demos.teleop import TeleopConfig
    from winjax.env import make_env
    from winjax.web.recorder import ServeOptions, serve_recorder

    out = WEB_OUT if args.out is None else args.out
    if out.endswith(".npz"):
        raise ValueError(
            f"--out {out}: with --web, --out is a folder (each saved demonstration is a file in it)"
        )
    _need_viser()  # before the env is built
    options = ServeOptions(
        out_dir=out,
        host=args.host,
        port=args.port,
        seed=args.seed,
        keep_on_disconnect=not args.discard_on_disconnect,
    )
    saved = serve_recorder(
        make_env(bundled_env_config(max_steps=args.max_steps)),
        options,
        TeleopConfig(bind_radius=args.bind_radius),
    )
    print(f"saved {len(saved)} demonstration(s) in {out}" + "".join(f"\n  {p}" for p in saved))
    return 0


def cmd_view(args) -> int:
    from winjax.web.server import check_port

    _need_viser()
    check_port(args.host, args.port)  # before a rollout that may take a while
    if args.demo:
        from winjax.demos.io import load_demos
        from winjax.env import EnvConfig, make_env
        from winjax.web.playback import playback_from_demo

        env = make_env(EnvConfig(backend="c", nthread=1))
        demos = load_demos(args.demo, scene=env)
        playback = playback_from_demo(env.scene, demos, args.episode, f"{args.demo}, episode {args.episode}")
    else:
        from winjax.web.playback import checkpoint_playback

        print(f"rolling out {args.checkpoint} from seed {args.seed}...", flush=True)
        env, playback = checkpoint_playback(args.checkpoint, args.seed, args.policy_seed, args.max_steps)
    from winjax.web.viewer import serve_viewer

    serve_viewer(env.scene, playback, args.host, args.port)
    return 0


def add_view_parser(subparsers) -> argparse.ArgumentParser:
    fmt = HelpFormatter
    v = subparsers.add_parser(
        "view",
        help="watch a checkpoint's deterministic rollout or a demonstration in a browser page",
        formatter_class=fmt,
    )
    what = v.add_mutually_exclusive_group(required=True)
    what.add_argument("--checkpoint", help="a run's out directory (or its checkpoints/ folder)")
    what.add_argument("--demo", help="a demonstration .npz file")
    v.add_argument("--episode", type=int, default=0, help="--demo: which episode of the file")
    v.add_argument("--seed", type=int, default=0, help="--checkpoint: the start state (env.reset key)")
    v.add_argument("--policy-seed", type=int, default=0, help="--checkpoint: which of the run's seeds")
    v.add_argument(
        "--max-steps", type=int, default=None, help="--checkpoint: rollout limit (default: the env's)"
    )
    v.add_argument("--host", default="127.0.0.1", help="the address to serve on (others: no authentication)")
    v.add_argument("--port", type=int, default=8080, help="the port to serve on")
    v.set_defaults(fn=cmd_view)
    return v
