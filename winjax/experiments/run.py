"""Running an experiment: its agents in groups of one compiled program, the lone agent, the peers, and
the whole run from preset to results file, plots and report.

Every agent (a setting times a seed) is one slice of a vmapped driver run (`winjax.ppo.driver.train`):
a whole group of agents is one compiled program, cut into chunks of ``eval_every`` updates with an eval
of the deterministic policy on fixed start states after each. Groups of at most ``max_agents`` run one
after another through the same program (the last group padded), so memory fits and progress shows.
Peers (brax's PPO on the same env, PyBullet + Stable-Baselines3 on a CPU) run in the same process,
after winjax, on the same machine.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Sequence

import numpy as np

from winjax import peers
from winjax.bench import provenance
from winjax.env.config import EnvConfig, warp_sized_for
from winjax.experiments import curves, record, stats
from winjax.experiments.analysis import PEERS, agent_times, analyse, peer_ratio
from winjax.experiments.report import report, solo_line
from winjax.experiments.spec import ConvergencePreset, Setting
from winjax.ppo.hparams import HParams


def warp_sized(p: ConvergencePreset) -> EnvConfig:
    """The preset's env, with MJX Warp's contact buffer sized for the largest batch one program steps.

    Warp allocates contacts for all worlds of a call together (`EnvConfig.warp_naconmax`): a group
    steps ``max_agents * num_envs`` worlds in training and ``max_agents * eval_episodes`` in evals.
    """
    worlds = min(p.max_agents, p.agents) * max(p.ppo.num_envs, p.criteria.eval_episodes)
    return warp_sized_for(p.env, worlds)


def warm_up(env) -> float:
    """Seconds to build and load MJX Warp's CUDA kernels for ``env`` (0 for other physics).

    Warp compiles its kernels on their first launch, not when XLA compiles the program: on a machine
    without Warp's kernel cache that was 100-130 s (H100), paid by whichever chunk runs first. A
    two-env reset and step launch them all once, so the groups' clocks count training, not the build
    (reported apart, like compile time).
    """
    if getattr(getattr(env, "physics", None), "impl", None) != "warp":
        return 0.0
    import jax

    t0 = time.perf_counter()
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 2))
    jax.block_until_ready(jax.jit(jax.vmap(env.step))(state, jax.numpy.zeros((2, env.action_size))))
    return time.perf_counter() - t0


def agent_hparams(p: ConvergencePreset, settings: Sequence[Setting]) -> list[HParams]:
    import jax.numpy as jnp

    out = []
    for s in settings:
        n = 0 if s.demo is None else s.n
        hp = p.hp.replace(**p.hp_changes(s.strategy)) if s.demo is not None else p.hp
        out.append(
            hp.replace(demo_updates=jnp.asarray(n, jnp.int32), demo_index=jnp.asarray(s.demo or 0, jnp.int32))
        )
    return out


def bundled_demo_set(p: ConvergencePreset, env):
    """The bundled demonstrations as the learner's `DemoSet` (`winjax.load_demos`), None for M1 only.

    Every bundled demo goes on device; a setting's demo index is the bundled episode's number.
    """
    if not p.demos:
        return None
    from winjax.demos.bundled import BUNDLED_DIR
    from winjax.demos.loading import load_demos

    demo_set = load_demos(BUNDLED_DIR, env, p.ppo, p.hp, retime=p.demo_retime)
    if max(p.demos) >= demo_set.num_demos:
        raise ValueError(f"preset {p.name} uses demo {max(p.demos)} but {demo_set.num_demos} are bundled")
    return demo_set


def run_group(
    env, p: ConvergencePreset, hps: list[HParams], demos, seed: int, progress: bool, programs=None, log=print
) -> dict:
    """One compiled program over ``len(hps)`` agents; returns their eval curves and the clock."""
    from winjax.ppo.driver import train
    from winjax.ppo.hparams import stack_hparams

    t0 = time.perf_counter()
    result = train(
        env,
        p.ppo,
        stack_hparams(hps),
        p.run_config(seed, len(hps)),
        demos,
        () if progress else (lambda info: log(_chunk_line(info, p)),),
        progress=progress,
        tensorboard=False,
        programs=programs,
    )
    total_s = time.perf_counter() - t0
    timing = result.history["timing"]
    # The clock at each eval: training and eval seconds so far (compiles apart).
    clock = np.cumsum([t["chunk_s"] + t["eval_s"] for t in timing])
    steps_rate = [t["env_steps_per_s"] for t in timing]
    return {
        "curves": curves.eval_curves(result.evals, len(hps)),
        "clock_s": clock,
        "compile_s": result.compile_s,
        "total_s": total_s,
        "updates": result.updates,
        "stop_reason": result.stop_reason,
        "env_steps_per_s": float(np.median(steps_rate[1:] or steps_rate)) if steps_rate else math.nan,
        "update_rows": result.history["updates"],
    }


def _chunk_line(info, p: ConvergencePreset) -> str:
    rates = [r["success_rate"] for r in info.evals if r.get("success_rate") is not None]
    done = sum(r >= p.criteria.success_rate for r in rates)
    return (
        f"winjax: update {info.updates}/{p.budget_updates}, {info.steps_per_s:,.0f} env steps/s, "
        f"success mean {np.mean(rates) if rates else math.nan:.2f}, {done}/{len(rates)} agents at threshold "
        f"(chunk {info.chunk_s:.1f}s, eval {info.eval_s:.1f}s, compiles so far {info.compile_s:.1f}s)"
    )


def run_winjax(p: ConvergencePreset, seed: int = 0, progress: bool = True, log=print, on_group=None) -> dict:
    """Trains every agent of the preset; per agent its curves, and per group its clock and compile.

    Agents share one compiled program, whatever their strategy (groups of at most ``max_agents``, the
    last one padded); ``on_group(partial_run)`` is called after each group, e.g. to write partial results.
    """
    from winjax.env import make_env
    from winjax.ppo.demo import hparams_for, union_strategy
    from winjax.ppo.driver import ProgramCache

    env = make_env(warp_sized(p))
    settings = p.settings()
    demos = bundled_demo_set(p, env)
    agents = [(s, k) for s in settings for k in range(p.seeds)]
    hps = agent_hparams(p, [s for s, _ in agents])
    run = {"env": env, "settings": settings, "agents": agents, "groups": [], "warmup_s": warm_up(env)}
    if demos is not None and demos.start_mask is not None:
        run["demo_starts"] = np.asarray(demos.start_mask).sum(axis=1)
    if run["warmup_s"]:
        log(
            f"winjax: MJX Warp kernels built and loaded in {run['warmup_s']:.1f}s (not counted in the clocks)"
        )
    # Every strategy in one program: compiled for their union, each agent's HParams switch off what
    # its own strategy lacks (winjax.ppo.demo.hparams_for), so strategies vmap like seeds and N.
    names = {
        st: dataclasses.replace(p.ppo, demo_strategy=p.composition(st)).demo_strategies for st in p.strategies
    }
    union = union_strategy(list(names.values()))
    hps = [hparams_for(hp, names[s.strategy], union) for hp, (s, _) in zip(hps, agents, strict=True)]
    group_preset = dataclasses.replace(p, ppo=dataclasses.replace(p.ppo, demo_strategy=union))
    programs = ProgramCache()
    size = min(p.max_agents, len(agents))
    label = "+".join(union)
    for start in range(0, len(agents), size):
        members = list(range(start, min(start + size, len(agents))))
        chunk = [hps[i] for i in members]
        real = len(chunk)
        chunk += [chunk[-1]] * (size - real)  # the last group padded: the same program runs it
        log(f"winjax: {label}: agents {members[0]}-{members[-1]} of {len(agents)} ({size} per program)")
        g = run_group(env, group_preset, chunk, demos, seed + members[0], progress, programs, log)
        g["agents"] = members
        g["strategy"] = label
        g["curves"] = {k: (v[:real] if v.ndim == 2 else v) for k, v in g["curves"].items()}
        g["update_rows"] = [r for r in g["update_rows"] if r["seed"] < real]
        run["groups"].append(g)
        log(
            f"winjax: group done in {g['total_s']:.1f}s (compile {g['compile_s']:.1f}s), "
            f"{g['updates']} updates, {g['env_steps_per_s']:,.0f} env steps/s, stop: {g['stop_reason']}"
        )
        if on_group is not None:
            on_group(run)
    return run


def run_solo(p: ConvergencePreset, seed: int, progress: bool, log=print) -> dict:
    """One agent alone, timed from the start including compilation (the single-agent figure)."""
    solo = dataclasses.replace(
        p, ppo=p.solo_ppo or p.ppo, seeds=1, demos=(), n_values=(), max_agents=1, solo=False
    )
    if p.solo_setting.demo is not None:
        solo = dataclasses.replace(solo, demos=(p.solo_setting.demo,), n_values=(p.solo_setting.n,))
    t0 = time.perf_counter()
    w = run_winjax(solo, seed + 10_000, progress, log)
    wall = time.perf_counter() - t0
    times = agent_times(solo, w)
    pick = [t for t in times if t["setting"] == p.solo_setting.name] or times
    g = w["groups"][0]
    t = pick[0]["times"]["success"]
    return {
        "setting": p.solo_setting.name,
        "ppo": dataclasses.asdict(solo.ppo),
        "compile_s": g["compile_s"],
        "warp_build_s": w["warmup_s"],
        "wall_s_total_with_setup": wall,
        "reached": t["reached"],
        "time_to_success": t,
        "env_steps_per_s": g["env_steps_per_s"],
    }


# ---------------------------------------------------------------------------------------------------
# Peers.


def run_brax(p: ConvergencePreset, env, log=print) -> dict:
    """brax's PPO on the same env (`winjax.peers.brax.train_to_threshold`), stopped at the same criteria.

    brax trains one agent, so it gets the lone winjax agent's learner (``solo_ppo``, which on a GPU
    steps 8x a group agent's envs) where the preset has one, and is compared with that agent.
    """
    brax = peers.load("brax")
    updates = p.brax_budget_updates or p.budget_updates
    return brax.train_to_threshold(env, p.solo_ppo or p.ppo, p.hp, updates, p.criteria, log)


def _brax_or_why_not(p: ConvergencePreset, env, log) -> dict:
    try:
        return run_brax(p, env, log)
    except Exception as e:  # a peer failing must not lose winjax's results
        return {"skipped": f"{type(e).__name__}: {e}"}


def run_sb3_peer(p: ConvergencePreset, peer: str, log=print) -> dict:
    """An SB3 peer on this CPU with the preset's criteria, for ``pybullet_budget_s`` seconds, if installed
    (extra ``peers``): ``pybullet``, the paper's own stack (PyBullet + Stable-Baselines3 PPO), or ``sb3``,
    SB3's PPO on winjax's own physics with the PyBullet peer's task, which beside PyBullet + SB3 separates
    the simulator from the learner.

    Its record gets the time to success as winjax's is defined (the first eval from which the criterion
    holds ``patience`` evals) and its training rate.
    """
    try:
        module = peers.load(peer)
    except ImportError as e:
        return {"skipped": str(e)}
    c = p.criteria
    run = dict(
        budget_s=p.pybullet_budget_s,
        seed=0,
        eval_every_steps=c.eval_every * p.ppo.env_steps_per_update,
        eval_episodes=c.eval_episodes,
        success_threshold=c.success_rate,
        patience=c.patience,
    )
    if peer == "pybullet":
        res, who = module.train(max_steps=p.env.max_steps, **run), "pybullet+sb3"
    else:
        res, who = (
            module.train(module.peer_env_config(p.env.max_steps, p.env.scene), **run),
            "sb3+winjax physics",
        )
    log(f"{who}: {res.get('train_steps_per_s', math.nan):,.0f} env steps/s training")
    evals = res.get("evals") or []
    i = stats.first_sustained([e.get("success_rate") for e in evals], c.success_rate, c.patience)
    res["time_to_success"] = (
        None if i is None else {"env_steps": evals[i]["env_steps"], "wall_s": evals[i]["wall_s"]}
    )
    res["env_steps_per_s"] = res.get("train_steps_per_s")
    return res


# ---------------------------------------------------------------------------------------------------
# A whole experiment.


def run_experiment(
    p: ConvergencePreset,
    out_dir: str | None,
    seed: int = 0,
    progress: bool = True,
    peers: bool = True,
    log=print,
) -> dict:
    """Runs the preset (winjax, the solo agent, the peers), writes JSON and plots, returns the results."""
    from winjax.ppo.checkpoint import hparams_to_json

    results: dict = {
        **record.header(p, seed),
        "description": p.description,
        "config": {
            "env": dataclasses.asdict(p.env),
            "ppo": dataclasses.asdict(p.ppo),
            "hp": hparams_to_json(p.hp),
            "seeds": p.seeds,
            "demos": list(p.demos),
            "demo_retime": p.demo_retime,
            "n_values": list(p.n_values),
            "budget_updates": p.budget_updates,
            "budget_minutes": p.budget_minutes,
            "max_agents": p.max_agents,
        },
    }
    t0 = time.perf_counter()
    partial_path = record.path(out_dir, p.name, ".partial") if out_dir else None

    def partial(w):
        if out_dir:
            t = agent_times(p, w)
            done = {r["setting"] for r in t}
            analysis = analyse(p, t) if "M1" in done else None
            update = dict(agents=t, settings_done=sorted(done), analysis=analysis)
            provenance.write_result(partial_path, dict(results, **update))

    w = run_winjax(p, seed, progress, log, on_group=partial)
    times = agent_times(p, w)
    groups = w["groups"]
    n_steps = sum(g["updates"] * p.ppo.env_steps_per_update * len(g["agents"]) for g in groups)
    run_s = sum(g["clock_s"][-1] for g in groups if len(g["clock_s"]))
    group_keys = ("agents", "strategy", "compile_s", "total_s", "updates", "stop_reason", "env_steps_per_s")
    results["winjax"] = {
        "agents": len(w["agents"]),
        "groups_run": len(groups),
        "compile_s": sum(g["compile_s"] for g in groups),
        "warp_build_s": w["warmup_s"],
        "run_s": run_s,
        "total_s": sum(g["total_s"] for g in groups),
        "env_steps_per_s": n_steps / run_s if run_s else math.nan,
        "groups": [{k: g[k] for k in group_keys} for g in groups],
        "m1_curve": curves.m1_wall_curve(w, p.ppo.env_steps_per_update),
    }
    results["agents"] = times
    results["analysis"] = analyse(p, times)
    results["analysis_updates"] = analyse(p, times, "updates")
    results["curves"] = curves.setting_curves(w, p)
    results["demo_diagnostics"] = curves.demo_diagnostics(w)
    results["curriculum"] = curves.curriculum(w)
    final_json = record.path(out_dir, p.name) if out_dir else None
    if final_json:
        # Written before the solo agent and the peers run, so one that fails or overruns loses
        # nothing of the agents' results.
        provenance.write_result(final_json, results)
    if p.solo:
        results["solo"] = run_solo(p, seed, progress, log)
        if final_json:
            provenance.write_result(final_json, results)
    if peers and p.brax:
        results["brax"] = _brax_or_why_not(p, w["env"], log)
    if peers and p.pybullet_budget_s:
        results["pybullet"] = run_sb3_peer(p, "pybullet", log)
        results["sb3_winjax"] = run_sb3_peer(p, "sb3", log)
    results["wall_s_total"] = time.perf_counter() - t0
    ratios = {k: peer_ratio(results, k) for k in PEERS if k in results}
    if any(ratios.values()):
        results["peer_ratios"] = {k: v for k, v in ratios.items() if v}
    results = record.save(results, out_dir, p.name)
    if partial_path and os.path.exists(partial_path):
        os.remove(partial_path)
    log(report(p, results))
    return results


def run_solo_only(
    p: ConvergencePreset,
    out_dir: str | None,
    seed: int = 0,
    progress: bool = True,
    log=print,
    brax: bool = False,
) -> dict:
    """Only the preset's single-agent timing, as ``convergence_<preset>_solo.json`` with provenance;
    with ``brax``, brax's PPO on the same learner next, compared with it (``_solo_brax.json``)."""
    results = {
        **record.header(p, seed),
        "env": dataclasses.asdict(p.env),
        "solo": run_solo(p, seed, progress, log),
    }
    log(solo_line(results["solo"]))
    if brax:
        from winjax.env import make_env

        lone = p.solo_ppo or p.ppo
        env = make_env(warp_sized_for(p.env, max(lone.num_envs, p.criteria.eval_episodes)))
        results["brax"] = _brax_or_why_not(p, env, log)
        ratio = peer_ratio(results, "brax")
        if ratio:
            results["peer_ratios"] = {"brax": ratio}
            log(ratio["text"])
    results = provenance.plain(results)
    if out_dir:
        provenance.write_result(record.path(out_dir, p.name, "_solo_brax" if brax else "_solo"), results)
    return results
