"""``winjax demos ...``: record, check, convert and describe demonstration files."""

from __future__ import annotations

import argparse
import json
import os
import sys

from winjax.runtime import HelpFormatter


def _env(max_steps: int):
    from winjax.demos.bundled import bundled_env_config
    from winjax.env import make_env

    return make_env(bundled_env_config(max_steps=max_steps))


RECORD_OUT = "demos/recorded.npz"


def cmd_record(args) -> int:
    if getattr(args, "web", False):
        return args.record_web(args)
    from winjax.demos.io import save_demos
    from winjax.demos.recorder import (
        demos_from_recordings,
        load_marker_trajectory,
        marker_source_from_array,
        record_headless,
    )
    from winjax.demos.teleop import TeleopConfig

    env = _env(args.max_steps)
    teleop = TeleopConfig(bind_radius=args.bind_radius)
    if args.marker or args.expert is not None:
        recordings = []
        for i in range(args.episodes):
            seed = args.seed + i
            if args.marker:
                source, kind = marker_source_from_array(load_marker_trajectory(args.marker)), "headless"
            else:
                from winjax.demos.expert import ScriptedExpert

                source, kind = ScriptedExpert(env.scene, args.expert + i), "scripted"
            rec = record_headless(env, source, seed, teleop=teleop)
            print(f"episode {i} (seed {seed}): {rec.status} after {rec.steps} steps ({rec.seconds:.1f} s)")
            recordings.append(rec)
    else:
        from winjax.demos.viewer import record_interactive

        recordings, kind = record_interactive(env, args.episodes, args.seed, teleop), "human"
    if not any(r.ok for r in recordings):
        print("winjax demos record: no recording installed the window; nothing written", file=sys.stderr)
        return 1
    demos = demos_from_recordings(env, recordings, kind)
    path = save_demos(args.out or RECORD_OUT, demos)
    print(f"wrote {demos.num_episodes} demonstration(s), {demos.lengths.tolist()} steps, to {path}")
    return 0


def _check_env():
    """The env files are checked against (the bundled demos' settings: the default scene)."""
    from winjax.demos.bundled import bundled_env_config
    from winjax.demos.loading import replay_env

    return replay_env(bundled_env_config())


def cmd_check(args) -> int:
    """The checks ``winjax train --demos`` runs (`winjax.demos.loading.check_demos`), with the reports."""
    import dataclasses

    from winjax.demos.loading import check_demos
    from winjax.demos.schema import DemoError
    from winjax.demos.validate import format_report

    env = _check_env()
    worst, out = 0, {}
    for path in args.files:
        try:
            checked = check_demos(path, env, state_tol=args.tol)
        except DemoError as e:
            print(f"winjax: error: {e}", file=sys.stderr)
            worst = max(worst, 2)
            continue
        files = list(dict.fromkeys(f for f, _ in checked.sources))
        for f in files:
            reports = [
                dataclasses.replace(r, episode=e)
                for (g, e), r in zip(checked.sources, checked.reports, strict=True)
                if g == f
            ]
            print(format_report(reports, f))
            out[f] = [r.__dict__ for r in reports]
        if checked.unusable():
            worst = max(worst, 1)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=float)
    return worst


def _read_any(path: str, env):
    from winjax.demos import convert
    from winjax.demos.io import load_demos

    if os.path.isdir(path):
        return convert.import_minari(path)
    if path.endswith((".hdf5", ".h5")):
        return convert.import_robomimic(path, env)
    if path.endswith(".csv"):
        return convert.import_csv(path, env)
    return load_demos(path)


def cmd_convert(args) -> int:
    from winjax.demos import convert
    from winjax.demos.io import save_demos

    env = _env(20000)
    demos = _read_any(args.src, env)
    dst = args.dst
    if args.to == "minari" or (args.to == "auto" and dst.endswith(os.sep)):
        out = convert.export_minari(demos, dst.rstrip(os.sep))
    elif args.to == "robomimic" or (args.to == "auto" and dst.endswith((".hdf5", ".h5"))):
        out = convert.export_robomimic(demos, dst)
    elif args.to == "csv" or (args.to == "auto" and dst.endswith(".csv")):
        out = convert.export_csv(demos, dst, args.episode)
    else:
        out = save_demos(dst, demos)
    print(f"wrote {out} ({demos.num_episodes} episode(s))")
    return 0


def _is_npz(path: str) -> bool:
    return path.endswith(".npz")


def cmd_import(args) -> int:
    """A foreign file (robomimic, Minari, CSV) into winjax's checked .npz.

    The set's metadata must describe the current scene and usable task settings
    (`winjax.demos.loading.check_claims`), as ``winjax train --demos`` and ``winjax demos check``
    require: no file is written that they would refuse as malformed.
    """
    from winjax.demos.io import save_demos
    from winjax.demos.loading import check_claims

    if _is_npz(args.src):
        raise ValueError(f"{args.src}: already a winjax .npz; `winjax demos check` validates it")
    if not _is_npz(args.out):
        raise ValueError(f"--out {args.out}: demos import writes a winjax .npz (a path ending in .npz)")
    env = _check_env()
    demos = _read_any(args.src, env)
    check_claims(demos, env, args.src)
    out = save_demos(args.out, demos)
    print(f"wrote {out} ({demos.num_episodes} episode(s))")
    return 0


def cmd_export(args) -> int:
    """A winjax .npz out to robomimic .hdf5, a Minari folder or CSV: ``convert`` with that direction."""
    if not _is_npz(args.src):
        raise ValueError(f"{args.src}: demos export reads a winjax .npz; `winjax demos import` reads others")
    if args.to == "auto" and _is_npz(args.dst):  # (--to offers no npz here)
        raise ValueError(
            f"{args.dst}: demos export writes robomimic .hdf5, a Minari folder (trailing /) or .csv"
        )
    return cmd_convert(args)


def cmd_retime(args) -> int:
    """A checked set replayed at the arm's speed (`winjax.demos.retime`) into a new .npz."""
    from winjax.demos.io import save_demos
    from winjax.demos.loading import check_demos, require_usable, retimed

    if not _is_npz(args.out):
        raise ValueError(f"--out {args.out}: demos retime writes a winjax .npz (a path ending in .npz)")
    env = _check_env()
    checked = check_demos(args.src, env)
    require_usable(checked)
    out, info = retimed(checked, env, args.max_action)
    path = save_demos(args.out, out)
    for e, (a, b, cap) in enumerate(
        zip(info.lengths_before, info.lengths_after, info.max_action, strict=True)
    ):
        print(f"  episode {e}: {a} -> {b} steps (at up to {cap:g} of the speed limit)")
    print(f"wrote {out.num_episodes} retimed demonstration(s) to {path}")
    return 0


def cmd_info(args) -> int:
    from winjax.demos.io import load_demos

    demos = load_demos(args.file)
    meta = demos.metadata
    print(
        f"{args.file}: {demos.num_episodes} episode(s), {int(demos.lengths.sum())} steps, source {meta['source']}, "
        f"scene {meta['scene_hash']}, recorded {meta['date']}"
    )
    for e in range(demos.num_episodes):
        k = demos.episode(e)["key_states"].tolist()
        print(f"  episode {e}: {demos.lengths[e]} steps, key states (initial, pickup, installation) {k}")
    return 0


FOREIGN_FORMATS = ("robomimic", "minari", "csv")


def _add_destination_options(p: argparse.ArgumentParser, formats: tuple[str, ...]) -> None:
    """``--to`` and ``--episode``, shared by ``convert`` and ``export``."""
    p.add_argument(
        "--to",
        choices=("auto", *formats),
        default="auto",
        help="destination format (auto: from dst's suffix)",
    )
    p.add_argument("--episode", type=int, default=0, help="the episode a CSV export writes")


def add_demos_subcommands(subparsers, record_web=None) -> argparse.ArgumentParser:
    """Adds ``demos`` with its subcommands to a ``winjax`` subparsers object; returns its parser.

    ``record_web``, if given, is ``(add_options, command)``: ``record`` gets the options, and
    ``record --web`` runs the command (the browser recorder, a layer above this one).
    """
    fmt = HelpFormatter
    p = subparsers.add_parser(
        "demos", help="record, check, import, export and convert demonstrations", formatter_class=fmt
    )
    sub = p.add_subparsers(dest="demos_command", required=True)

    r = sub.add_parser(
        "record",
        help="record demonstrations: a browser page (--web), the viewer, or headless from a marker trajectory",
        formatter_class=fmt,
    )
    r.add_argument(
        "--out",
        default=None,
        help=f"the .npz to write (default {RECORD_OUT}; with --web a folder, demos/web)",
    )
    r.add_argument("--episodes", type=int, default=1, help="how many successful recordings to make")
    r.add_argument("--seed", type=int, default=0, help="start state of the first episode (env.reset key)")
    r.add_argument(
        "--marker", default=None, help="headless: a marker trajectory (.npy/.csv (T, 7) or a demo .npz)"
    )
    r.add_argument("--expert", type=int, default=None, help="headless: the scripted expert with this seed")
    r.add_argument("--max-steps", type=int, default=20000, help="episode step limit (demos last 5800-7900)")
    r.add_argument("--bind-radius", type=float, default=0.05, help="marker-to-tool distance that binds [m]")
    r.set_defaults(fn=cmd_record)
    if record_web is not None:
        add_options, command = record_web
        add_options(r)
        r.set_defaults(record_web=command)

    c = sub.add_parser(
        "check", help="validate demonstration files (replay, events, quality)", formatter_class=fmt
    )
    c.add_argument("files", nargs="+", help=".npz files or folders of them (as train --demos reads them)")
    c.add_argument("--tol", type=float, default=1e-4, help="largest replay-vs-log state difference")
    c.add_argument("--json", default=None, help="also write the reports here")
    c.set_defaults(fn=cmd_check)

    v = sub.add_parser(
        "convert", help="convert between .npz, robomimic .hdf5, Minari folders and CSV", formatter_class=fmt
    )
    v.add_argument("src", help=".npz, .hdf5/.h5 (robomimic), .csv (21-number states) or a Minari folder")
    v.add_argument("dst", help="destination (a trailing / means a Minari folder)")
    _add_destination_options(v, ("npz", *FOREIGN_FORMATS))
    v.set_defaults(fn=cmd_convert)

    im = sub.add_parser(
        "import",
        help="robomimic .hdf5, a Minari folder or CSV into a checked winjax .npz",
        formatter_class=fmt,
    )
    im.add_argument("src", help=".hdf5/.h5 (robomimic), .csv (21-number states) or a Minari folder")
    im.add_argument("--out", default="demos/imported.npz", help="the .npz to write")
    im.set_defaults(fn=cmd_import)

    ex = sub.add_parser(
        "export", help="a winjax .npz to robomimic .hdf5, a Minari folder or CSV", formatter_class=fmt
    )
    ex.add_argument("src", help="a winjax .npz")
    ex.add_argument("dst", help="destination: .hdf5/.h5, .csv, or a folder with a trailing / (Minari)")
    _add_destination_options(ex, FOREIGN_FORMATS)
    ex.set_defaults(fn=cmd_export)

    t = sub.add_parser(
        "retime",
        help="replay demonstrations at the arm's speed: the same joint-target path in fewer steps",
        formatter_class=fmt,
    )
    t.add_argument("src", help="an .npz or a folder of them (as train --demos reads them)")
    t.add_argument("--out", default="demos/retimed.npz", help="the .npz to write")
    t.add_argument(
        "--max-action", type=float, default=1.0, help="largest merged action, a fraction of the speed limit"
    )
    t.set_defaults(fn=cmd_retime)

    i = sub.add_parser("info", help="describe a demonstration file", formatter_class=fmt)
    i.add_argument("file")
    i.set_defaults(fn=cmd_info)
    return p
