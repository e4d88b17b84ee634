"""The web recorder's physics loop against its 60 Hz deadline, with a browser connected.

The recorder page (`winjax.web.recorder`) records the scripted expert's quick demonstration again and
again for ``--seconds`` per scenario, and every control step's work (target read, teleop IK, the C
backend's step, the scene update) is timed by the loop's own clock (`winjax.web.pacing`). Scenarios:

* ``alone``: no browser; the target is set from the server at the plan's pace (the loop's own cost);
* ``watch``: a headless Chromium shows the page while the server sets the target;
* ``type``: the browser types the target into the page's fields (the browser test's way).

The browser runs in its own process, as a person's would, on the same CPU (software WebGL), so on a
2-core machine it competes with the loop for the cores.

    python -m winjax.bench.recorder_latency --seconds 30            # the 2-core CPU figure
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import tempfile
import time

import numpy as np

from winjax.bench import provenance
from winjax.checks import POSITIVE, check

SCENARIOS = ("alone", "watch", "type")


def _browser(url: str, plan, dt: float, typing: bool, stop) -> None:
    """The browser process: shows the page (and, ``typing``, records through it) until ``stop``."""
    from winjax.web.browser import PageControls, browser_page, drive_plan

    with browser_page(url) as page:
        c = PageControls(page, "ready ·")
        c.dismiss_notifications()
        while not stop.is_set():
            if not typing:
                time.sleep(0.2)
                continue
            c.press("Start")
            drive_plan(c, plan, dt)
            c.wait_for_text("Verdict:", timeout_s=120)
            c.press("Discard")
            c.wait_for_text("discarded")


def _drive_recorder(rec, plan, dt: float, until) -> None:
    """One recording with the plan's targets set from the server (as `drive_plan` types them)."""
    rec.start()
    t0 = time.perf_counter()
    for i, (pos, quat) in enumerate(zip(plan.positions, plan.quats, strict=True)):
        if i == plan.pickup:
            while not rec.grasped and rec.phase == "recording":
                time.sleep(0.01)
            t0 = time.perf_counter() - (plan.steps[i] - plan.steps[0]) * dt
        rec.set_target(pos, quat)
        lag = t0 + (plan.steps[i] - plan.steps[0]) * dt - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
        if rec.phase != "recording" or until():
            break
    rec.stop()
    while rec.phase not in ("stopped", "ready"):
        time.sleep(0.02)
    rec.discard()


def run_scenario(page, plan, scenario: str, seconds: float) -> dict:
    """Times ``seconds`` of recorded control steps in one scenario; returns its row."""
    from winjax.web.server import page_url

    rec, clock = page.recorder, page.recorder.clock
    dt = rec.env.config.scene.control_dt
    target_steps = int(round(seconds / dt))
    stop = multiprocessing.get_context("spawn").Event()
    child = None
    if scenario != "alone":
        url = page_url("127.0.0.1", page.server.get_port())
        args = (url, plan, dt, scenario == "type", stop)
        child = multiprocessing.get_context("spawn").Process(target=_browser, args=args, daemon=True)
        child.start()
        while not page.server.get_clients():
            if not child.is_alive():
                raise RuntimeError(f"the browser process ended with code {child.exitcode}")
            time.sleep(0.1)
        time.sleep(3.0)  # the page's first scene and GUI are drawn
    clock.clear()
    t0 = time.perf_counter()
    try:
        while len(clock.work) < target_steps:
            if scenario == "type":
                time.sleep(0.2)
                if not child.is_alive():
                    raise RuntimeError(f"the browser process ended with code {child.exitcode}")
            else:
                _drive_recorder(rec, plan, dt, until=lambda: len(clock.work) >= target_steps)
        work, late = list(clock.work)[:target_steps], list(clock.late)[:target_steps]
    finally:
        stop.set()
        if child is not None:
            child.join(timeout=180)
            if child.is_alive():
                child.terminate()
        if rec.phase in ("recording", "paused", "stopped"):
            rec.discard()
        while rec.phase != "ready":
            time.sleep(0.05)
    w = np.asarray(work) * 1e3
    return {
        "scenario": scenario,
        "browser": scenario != "alone",
        "steps": len(w),
        "wall_s": time.perf_counter() - t0,
        "p50_ms": float(np.percentile(w, 50)),
        "p90_ms": float(np.percentile(w, 90)),
        "p99_ms": float(np.percentile(w, 99)),
        "max_ms": float(w.max()),
        "missed": int(sum(late)),
        "missed_fraction": sum(late) / len(late),
    }


def latency(seconds: float, scenarios=SCENARIOS, seed: int = 0, display_hz: float | None = None) -> dict:
    from winjax.demos.bundled import bundled_env_config
    from winjax.env import make_env
    from winjax.web.plan import expert_plan
    from winjax.web.recorder import DISPLAY_HZ, RecorderPage
    from winjax.web.server import free_port, open_server

    env = make_env(bundled_env_config())
    plan = expert_plan(env, seed)
    server = open_server("127.0.0.1", free_port(), "winjax recorder")
    try:
        with tempfile.TemporaryDirectory() as out:
            display_hz = DISPLAY_HZ if display_hz is None else display_hz
            page = RecorderPage(server, env, out, display_hz=display_hz, seed=seed)
            rows = [run_scenario(page, plan, s, seconds) for s in scenarios]
            page.close()
    finally:
        server.stop()
    dt = env.config.scene.control_dt
    return {
        **provenance.stamped("recorder_latency"),
        "config": {
            "seconds_per_scenario": seconds,
            "scenarios": list(scenarios),
            "control_hz": 1.0 / dt,
            "display_hz": display_hz,
            "deadline_ms": dt * 1e3,
            "plan": {"seed": seed, "waypoints": len(plan.positions), "expert_steps": plan.expert_steps},
            "cpus": os.cpu_count(),
            "browser": "headless Chromium (software WebGL), its own process",
        },
        "rows": rows,
    }


def report(r: dict) -> str:
    lines = [f"recorder loop at {r['config']['control_hz']:.0f} Hz on {r['device']}:"]
    for row in r["rows"]:
        lines.append(
            f"  {row['scenario']:>5}: p50 {row['p50_ms']:.2f} ms, p99 {row['p99_ms']:.2f} ms, max "
            f"{row['max_ms']:.1f} ms; {row['missed']} of {row['steps']} deadlines missed "
            f"({100 * row['missed_fraction']:.1f} %)"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=30.0, help="recorded control time per scenario [s]")
    p.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    p.add_argument("--seed", type=int, default=0, help="the start state and the expert's plan")
    p.add_argument(
        "--display-hz", type=float, default=None, help="scene updates sent per second (default: the page's)"
    )
    p.add_argument("--out", default=provenance.default_out("recorder_latency.json"))
    args = p.parse_args(argv)
    check("--seconds", args.seconds, POSITIVE)
    r = latency(args.seconds, tuple(args.scenarios), args.seed, args.display_hz)
    provenance.write_result(args.out, r)
    print(report(r))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
