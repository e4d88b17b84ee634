"""Environment throughput: control and physics steps/s against batch size, compile time apart.

Compares, on the same model and machine:
  * winjax's ``step`` (the whole task: actions, physics substeps, rewards, auto-reset) on a backend,
  * bare ``mjx.step`` in a ``lax.scan`` (MJX backend) -> winjax's overhead,
  * bare threaded ``mujoco.rollout`` (C backend) -> the cost of reaching it from JAX.

Usage:
  python benchmarks/env_throughput.py --backend c --batch 1 16 64 256
  python benchmarks/env_throughput.py --backend mjx --impl jax --batch 1024 4096 16384
  winjax bench env --backend c --batch 16 64    # the same, fewer options
Prints a table and writes a result (`winjax.bench.provenance`) to --out (default runs/env_throughput.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import jax
import numpy as np

from winjax.bench import provenance


def time_fn(fn, *args, reps: int):
    """(compile seconds, best run seconds) of a jitted fn."""
    t = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(compiled(*args))  # warm-up run
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t)
    return compile_s, best


# Every timed run starts from the same batch and draws the same actions, so the replayed baseline
# steps exactly the states winjax's timed run stepped.
def start_batch(env, batch: int):
    """The batch of fresh starts every benchmark here begins from (keys from ``key(0)``)."""
    return jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), batch))


ACTIONS_KEY = 1  # the key of the timed runs' actions


def random_actions(key, batch: int):
    """One control step's actions for the batch: uniform in [-1, 1]."""
    return jax.random.uniform(key, (batch, 7), minval=-1.0, maxval=1.0)


def bench_winjax(env, batch: int, steps: int, reps: int) -> dict:
    state = start_batch(env, batch)

    @jax.jit
    def run(state, key):
        def body(s, k):
            a = random_actions(k, batch)
            return jax.vmap(env.step)(s, a), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    compile_s, run_s = time_fn(run, state, jax.random.key(ACTIONS_KEY), reps=reps)
    n = batch * steps
    return {
        "compile_s": compile_s,
        "run_s": run_s,
        "control_steps_per_s": n / run_s,
        "physics_steps_per_s": n * env.physics.substeps / run_s,
    }


def bench_bare_mjx(env, batch: int, steps: int, reps: int) -> dict:
    from mujoco import mjx

    phys = env.physics
    state = start_batch(env, batch).physics
    model = phys.model

    @jax.jit
    def run(d):
        def body(d, _):
            return jax.vmap(mjx.step, in_axes=(None, 0))(model, d), None

        return jax.lax.scan(body, d, None, length=steps * phys.substeps)[0]

    compile_s, run_s = time_fn(run, state, reps=reps)
    n = batch * steps * phys.substeps
    return {"compile_s": compile_s, "run_s": run_s, "physics_steps_per_s": n / run_s}


# What a control step's physics reads from the state it starts at (the rest MJX derives from them).
_REPLAY_FIELDS = ("qpos", "qvel", "ctrl", "eq_active", "mocap_pos", "mocap_quat", "qacc_warmstart", "time")


def record_workload(env, state, key, steps: int) -> dict:
    """What each of ``steps`` winjax control steps (`random_actions` from ``key``, as ``bench_winjax``
    draws them) started from: the `_REPLAY_FIELDS` with that step's servo targets, each
    [steps, batch, ...]."""
    from winjax.env.core import control_target

    batch = state.obs.shape[0]

    @jax.jit
    def record(state, key):
        def body(s, k):
            a = random_actions(k, batch)
            d = s.physics.replace(ctrl=jax.vmap(control_target, in_axes=(None, 0, 0))(env, s.physics, a))
            return jax.vmap(env.step)(s, a), {f: getattr(d, f) for f in _REPLAY_FIELDS}

        return jax.lax.scan(body, state, jax.random.split(key, steps))[1]

    return jax.block_until_ready(record(state, key))


def replay_fn(env, keep_qpos: bool = False):
    """A jitted ``(physics, recorded) -> final physics`` stepping bare ``mjx.step`` from each recorded
    control step's start (``keep_qpos``: also every step's resulting ``qpos``, [steps, batch, nq])."""
    from mujoco import mjx

    model, substeps = env.physics.model, env.physics.substeps

    def control_step(d, start):
        d = d.replace(**start)
        d = jax.lax.scan(
            lambda d, _: (jax.vmap(mjx.step, in_axes=(None, 0))(model, d), None), d, None, length=substeps
        )[0]
        return d, d.qpos if keep_qpos else None

    @jax.jit
    def run(d, recorded):
        d, qpos = jax.lax.scan(control_step, d, recorded)
        return (d, qpos) if keep_qpos else d

    return run


def bench_bare_mjx_replay(env, batch: int, steps: int, reps: int) -> dict:
    """Bare ``mjx.step`` on winjax's own workload: the exact states and servo targets one winjax run
    (random actions, auto-resets) stepped, replayed one control step at a time.

    The keyframe baseline (``bench_bare_mjx``) steps an idle arm at its start, whose solver converges
    in fewer iterations than a moving arm in contact; against this one, what remains is the task's
    own work (actions, rewards, collision geometry, observation, auto-reset). The replay reproduces
    winjax's physics exactly (``tests/test_bench_env_throughput.py``).
    """
    state = start_batch(env, batch)
    recorded = record_workload(env, state, jax.random.key(ACTIONS_KEY), steps)
    compile_s, run_s = time_fn(replay_fn(env), state.physics, recorded, reps=reps)
    n = batch * steps * env.physics.substeps
    return {"compile_s": compile_s, "run_s": run_s, "physics_steps_per_s": n / run_s}


def bench_bare_rollout(env, batch: int, steps: int, reps: int, per_control_step: bool) -> dict:
    import mujoco
    from mujoco import rollout

    m = env.scene.mj_model
    nthread = env.physics.host.nthread
    d0 = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d0, 0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d0, s0, spec)
    state = np.tile(s0, (batch, 1))
    ctrl = np.tile(d0.ctrl, (batch, 1))[:, None]
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    sub = env.physics.substeps
    best = float("inf")
    with rollout.Rollout(nthread=nthread) as pool:
        for _ in range(reps + 1):
            t = time.perf_counter()
            if per_control_step:
                for _ in range(steps):
                    out, _ = pool.rollout(m, datas, state, ctrl, nstep=sub)
                    state[:, :] = out[:, -1]
            else:
                pool.rollout(m, datas, state, ctrl, nstep=steps * sub)
            best = min(best, time.perf_counter() - t)
    return {"run_s": best, "physics_steps_per_s": batch * steps * sub / best, "nthread": nthread}


def bench_bare_replay(env, batch: int, steps: int, reps: int) -> dict:
    """Bare threaded ``mujoco.rollout`` on winjax's own workload: the exact states and controls that
    one winjax run (random actions, auto-resets) sent to the C backend, replayed one control step a
    call. The keyframe baselines step an idle arm, which is cheaper physics than a moving one in
    contact; this one leaves only the cost of reaching the physics from JAX and the task's own work.
    """
    from winjax.physics import cmujoco

    host = env.physics.host
    recorded, inner = [], host._rollout
    host._rollout = lambda *a: recorded.append([np.array(x) for x in a]) or inner(*a)
    try:
        bench_winjax(env, batch, steps, reps=1)
    finally:
        host._rollout = inner
    recorded = recorded[-steps:]  # the timed call's steps (the compile's trace makes no callbacks)
    m, sub = env.scene.mj_model, env.physics.substeps
    calls = []
    for inputs in recorded:
        state, control = host.pack(*inputs)
        calls.append((state, np.repeat(control, sub, axis=1)))
    datas = host.datas
    out_state = np.zeros((batch, sub, 1 + m.nq + m.nv))
    out_sensor = np.zeros((batch, sub, m.nsensordata))
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        for state, control in calls:
            host.pool.rollout(
                [m] * batch,
                datas,
                state,
                control,
                control_spec=cmujoco._CONTROL_SPEC,
                nstep=sub,
                state=out_state,
                sensordata=out_sensor,
                skip_checks=True,
            )
        best = min(best, time.perf_counter() - t)
    return {"run_s": best, "physics_steps_per_s": batch * len(calls) * sub / best, "calls": len(calls)}


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Adds the benchmark's options to ``p`` (this module's command line and ``winjax bench env``);
    returns it."""
    p.add_argument("--backend", choices=("c", "mjx"), default="c", help="physics backend")
    p.add_argument("--impl", choices=("jax", "warp"), default="jax", help="MJX implementation")
    p.add_argument("--batch", type=int, nargs="+", default=[1, 16, 64, 256], help="batch sizes, a row each")
    p.add_argument("--steps", type=int, default=100, help="control steps per timed call")
    p.add_argument("--reps", type=int, default=3, help="timed calls per row (the best counts)")
    p.add_argument("--contacts-per-env", type=int, default=24, help="MJX Warp contact buffer per env")
    p.add_argument("--no-bare", action="store_true", help="skip the bare mjx.step / rollout comparison")
    p.add_argument(
        "--mjx-baselines",
        nargs="+",
        choices=("idle", "replay"),
        default=["idle", "replay"],
        help="bare mjx.step from the idle keyframe and/or on winjax's replayed workload",
    )
    p.add_argument("--xla-default", action="store_true", help="keep XLA's default CPU fusion emitters")
    p.add_argument("--out", default=provenance.default_out("env_throughput.json"), help="JSON results path")
    return p


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    return run(add_arguments(p).parse_args(argv))


def run(args) -> dict:
    """The benchmark for parsed options (`add_arguments`); prints a table, writes JSON."""
    if not args.xla_default:
        # Before JAX starts: the legacy XLA:CPU fusion route keeps MJX usable on a CPU (docs/findings.md).
        from winjax.runtime import prepare_jax_runtime

        prepare_jax_runtime()

    from winjax.env import EnvConfig, make_env

    rows = []
    for batch in args.batch:
        # Warp sizes its contact buffer for the whole batch; the JAX implementation needs nothing.
        naconmax = args.contacts_per_env * batch if args.impl == "warp" else None
        env = make_env(EnvConfig(backend=args.backend, mjx_impl=args.impl, warp_naconmax=naconmax))
        row = {"batch": batch, "winjax": bench_winjax(env, batch, args.steps, args.reps)}
        if not args.no_bare:
            if args.backend == "mjx":
                rate = row["winjax"]["physics_steps_per_s"]
                if "idle" in args.mjx_baselines:
                    row["bare_mjx"] = bench_bare_mjx(env, batch, args.steps, args.reps)
                    row["overhead"] = row["bare_mjx"]["physics_steps_per_s"] / rate - 1
                if "replay" in args.mjx_baselines:
                    row["bare_mjx_replay"] = bench_bare_mjx_replay(env, batch, args.steps, args.reps)
                    row["overhead_vs_replay"] = row["bare_mjx_replay"]["physics_steps_per_s"] / rate - 1
            else:
                if env.physics.callback != "pure":
                    # The same step through jax.pure_callback, side by side: what the thinner call saves.
                    pure = dataclasses.replace(env, physics=dataclasses.replace(env.physics, callback="pure"))
                    row["winjax_pure_callback"] = bench_winjax(pure, batch, args.steps, args.reps)
                row["bare_rollout_per_step"] = bench_bare_rollout(env, batch, args.steps, args.reps, True)
                row["bare_rollout_one_call"] = bench_bare_rollout(env, batch, args.steps, args.reps, False)
                row["vs_bare_one_call"] = (
                    row["winjax"]["physics_steps_per_s"] / row["bare_rollout_one_call"]["physics_steps_per_s"]
                )
                if env.physics.host.pool is not None:
                    row["bare_replay"] = bench_bare_replay(env, batch, args.steps, args.reps)
                    row["vs_bare_replay"] = (
                        row["winjax"]["physics_steps_per_s"] / row["bare_replay"]["physics_steps_per_s"]
                    )
        rows.append(row)
        w = row["winjax"]
        extra = ""
        if "overhead" in row:
            extra += (
                f"  bare mjx.step {row['bare_mjx']['physics_steps_per_s']:12,.0f} phys/s  "
                f"overhead {100 * row['overhead']:+.1f}%"
            )
        if "overhead_vs_replay" in row:
            extra += (
                f"  same-workload replay {row['bare_mjx_replay']['physics_steps_per_s']:12,.0f} phys/s  "
                f"overhead {100 * row['overhead_vs_replay']:+.1f}%"
            )
        if "vs_bare_one_call" in row:
            extra = (
                f"  bare rollout {row['bare_rollout_one_call']['physics_steps_per_s']:10,.0f} phys/s "
                f"(per-step calls {row['bare_rollout_per_step']['physics_steps_per_s']:10,.0f})  "
                f"winjax/bare {row['vs_bare_one_call']:.2f}"
            )
            if "winjax_pure_callback" in row:
                extra += (
                    f"  (pure_callback {row['winjax_pure_callback']['physics_steps_per_s']:10,.0f} phys/s)"
                )
            if "vs_bare_replay" in row:
                extra += (
                    f"  same-workload replay {row['bare_replay']['physics_steps_per_s']:10,.0f} phys/s  "
                    f"winjax/replay {row['vs_bare_replay']:.2f}"
                )
        print(
            f"batch {batch:6d}  compile {w['compile_s']:6.1f}s  control {w['control_steps_per_s']:12,.0f}/s  "
            f"physics {w['physics_steps_per_s']:12,.0f}/s{extra}",
            flush=True,
        )

    result = provenance.stamped(
        "env_throughput",
        config={
            "backend": env.backend,
            "c_callback": getattr(env.physics, "callback", None),
            "impl": args.impl,
            "substeps": env.physics.substeps,
            "steps_per_call": args.steps,
            "reps": args.reps,
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "solver_iterations": env.scene.config.solver_iterations,
            "ls_iterations": env.scene.config.solver_ls_iterations,
        },
        rows=rows,
    )
    provenance.write_result(args.out, result)
    return result
