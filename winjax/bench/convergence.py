"""Wall-clock to convergence: the paper's experiment (M1 against ten M2 agents) with many seeds.

Every agent (a setting — M1, or M2 with demonstration d and N demo updates — times a seed) is one
slice of a vmapped driver run (`winjax.ppo.driver.train`): a whole group of agents is one compiled
program, cut into chunks of ``eval_every`` updates with an eval of the deterministic policy on fixed
start states after each. Groups of at most ``max_agents`` run one after another through the same
program (the last group padded), so memory fits and progress shows. Time to threshold is read off the
eval history with criteria fixed before the run (`Criteria`) and censored at the budget; the statistics
are in `winjax.bench.stats`. Peers (brax's PPO on the same env, PyBullet + Stable-Baselines3 on a CPU)
run in the same process, after winjax, on the same machine.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Sequence

import numpy as np

from winjax import peers
from winjax.bench import provenance, stats
from winjax.env.config import EnvConfig
from winjax.ppo import presets as training
from winjax.ppo.config import HParams, PPOConfig
from winjax.ppo.run_config import RunConfig


@dataclasses.dataclass(frozen=True)
class Criteria:
    """Convergence criteria, fixed before a run and written into its results.

    Attributes:
        eval_every: K, updates between evaluations.
        eval_episodes: fixed start states of every evaluation (the same for all agents).
        eval_steps: eval horizon (None: the env's ``max_steps``).
        patience: M, consecutive evaluations a criterion must hold for.
        success_rate: the success threshold (fraction of eval episodes installed, ``>=``).
        task_returns: the paper's thresholds on the mean task return (unshaped reward, ``>``).
    """

    eval_every: int = 10
    eval_episodes: int = 32
    eval_steps: int | None = None
    patience: int = 3
    success_rate: float = 0.9
    task_returns: tuple[float, ...] = (0.0, 2.97)

    def __post_init__(self):
        for name in ("eval_every", "eval_episodes", "patience"):
            if getattr(self, name) < 1:
                raise ValueError(f"Criteria.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 < self.success_rate <= 1.0:
            raise ValueError(f"Criteria.success_rate must lie in (0, 1], got {self.success_rate}")

    def thresholds(self) -> list[dict]:
        """Each criterion as ``{name, metric, threshold, strict}``; the first is the primary one."""
        rows = [
            {"name": "success", "metric": "success_rate", "threshold": self.success_rate, "strict": False}
        ]
        rows += [
            {"name": f"return>{r:g}", "metric": "task_return", "threshold": r, "strict": True}
            for r in self.task_returns
        ]
        return rows


@dataclasses.dataclass(frozen=True)
class Setting:
    """One arm of the experiment: M1 (``demo`` None) or M2 with demonstration ``demo``, N updates and a
    demo strategy (`winjax.ppo.demo.STRATEGIES`; ``paper`` is the paper's method)."""

    demo: int | None
    n: int
    strategy: str = "paper"

    @property
    def name(self) -> str:
        if self.demo is None:
            return "M1"
        tail = "" if self.strategy == "paper" else f" {self.strategy}"
        return f"M2 d{self.demo} N{self.n}{tail}"


@dataclasses.dataclass(frozen=True)
class ConvergencePreset:
    """A complete, frozen benchmark set-up.

    Attributes:
        seeds: runs per setting.
        demos: bundled demonstrations used (indices); empty: M1 only.
        n_values: N values swept for every demonstration.
        budget_updates: updates per agent at most (time to threshold is censored here).
        budget_minutes: wall-clock limit per group (None: none); agents stopped by it are censored at
            the update they reached.
        max_agents: agents per compiled program (a group).
        solo: also train one agent (``solo_setting``) alone, for the single-agent time to threshold.
        solo_ppo: the solo agent's learner (None: ``ppo``); a lone agent leaves a GPU idle at the
            group's batch, so it gets a wider one.
        brax: run brax's PPO on the same env with the lone agent's learner (``solo_ppo`` or ``ppo``), for
            ``brax_budget_updates`` updates.
        pybullet_budget_s: train each SB3 peer (PyBullet + SB3, SB3 on winjax's physics) this long (None: not run).
        paper_seed0: also report the paper's one-seed protocol (seed 0 of each setting).
        strategies: demo strategies compared, all in one compiled program (`union_strategy`); M1's
            setting is labelled with the first.
        strategy_n: ``(strategy, N)`` pairs: a strategy that runs at its own N instead of
            ``n_values`` (a curriculum runs for as long as it needs, not for the paper's 20 updates).
    """

    name: str
    description: str
    env: EnvConfig
    ppo: PPOConfig
    hp: HParams
    criteria: Criteria
    seeds: int
    demos: tuple[int, ...]
    n_values: tuple[int, ...]
    budget_updates: int
    budget_minutes: float | None = None
    max_agents: int = 64
    solo: bool = True
    solo_setting: Setting = Setting(None, 0)
    solo_ppo: PPOConfig | None = None
    brax: bool = True
    brax_budget_updates: int | None = None
    pybullet_budget_s: float | None = None
    paper_seed0: bool = False
    strategies: tuple[str, ...] = ("paper",)
    strategy_n: tuple[tuple[str, int], ...] = ()

    def settings(self) -> list[Setting]:
        own = dict(self.strategy_n)
        out = [Setting(None, 0, self.strategies[0])]
        for st in self.strategies:
            ns = (own[st],) if st in own else self.n_values
            out += [Setting(d, n, st) for d in self.demos for n in ns]
        return out

    @property
    def agents(self) -> int:
        return self.seeds * len(self.settings())

    def run_config(self, seed: int, agents: int) -> RunConfig:
        """The driver's `RunConfig` for one group of ``agents`` agents from base seed ``seed``."""
        c = self.criteria
        return RunConfig(
            seed=seed,
            seeds=agents,
            eval_every=c.eval_every,
            eval_episodes=c.eval_episodes,
            eval_steps=c.eval_steps,
            success_threshold=c.success_rate,
            patience=c.patience,
            budget_updates=self.budget_updates,
            budget_minutes=self.budget_minutes,
        )


def _shaped_quick_env(**overrides) -> EnvConfig:
    """The ``quick`` training preset's task (C MuJoCo, rich observation, shaped, 200 steps)."""
    return dataclasses.replace(training.preset("quick").env, **overrides)


def _cpu_quick() -> ConvergencePreset:
    # Exercises the whole pipeline in about two minutes on a 2-core CPU (run in CI); converges nothing.
    env = _shaped_quick_env(max_steps=40)
    ppo = PPOConfig(num_envs=8, unroll_length=8, num_minibatches=2, num_epochs=2, num_updates=4, demo_slot=16)
    hp = HParams.create(policy_lr=1e-3, value_lr=1e-3, gamma=0.98, demo_updates=2)
    crit = Criteria(eval_every=2, eval_episodes=2, patience=1)
    return ConvergencePreset(
        "shaped-cpu-quick",
        "the whole pipeline in minutes on a 2-core CPU (2 seeds x {M1, 2 demos x 2 strategies} x N 2; "
        "no convergence)",
        env,
        ppo,
        hp,
        crit,
        seeds=2,
        demos=(0, 1),
        n_values=(2,),
        budget_updates=4,
        max_agents=4,
        brax=True,
        brax_budget_updates=4,
        strategies=("paper", "recompute+dapg"),
    )


def _cpu() -> ConvergencePreset:
    # The same-CPU comparison: winjax's C-MuJoCo path against brax and PyBullet + SB3, 10 minutes each.
    # The quick preset with 128 envs, the batch that reached the threshold in ~250 updates.
    quick = training.preset("quick")
    env, hp = quick.env, quick.hp
    ppo = dataclasses.replace(quick.ppo, num_envs=128, num_updates=400)
    crit = Criteria(eval_every=10, eval_episodes=32, patience=2)
    return ConvergencePreset(
        "shaped-cpu-peers",
        "one M1 agent on a 2-core CPU against brax and PyBullet + SB3, 10 minutes each",
        env,
        ppo,
        hp,
        crit,
        seeds=1,
        demos=(),
        n_values=(),
        budget_updates=400,
        budget_minutes=10.0,
        max_agents=1,
        solo=False,
        brax=True,
        pybullet_budget_s=600.0,
    )


def _gpu_ppo(num_envs: int, updates: int, demo_slot: int, unroll: int = 32) -> PPOConfig:
    return PPOConfig(
        num_envs=num_envs,
        unroll_length=unroll,
        num_minibatches=4,
        num_epochs=4,
        num_updates=updates,
        policy_hidden=(64, 64),
        value_hidden=(64, 64),
        demo_slot=demo_slot,
    )


def _gpu_env(**overrides) -> EnvConfig:
    base = dict(backend="mjx", mjx_impl="warp", observation="rich", max_steps=200)
    base.update(overrides)
    return EnvConfig.shaped(**base)


def _gpu_hp(**overrides) -> HParams:
    base = dict(policy_lr=1e-3, value_lr=1e-3, gamma=0.98, init_log_std=-0.5, demo_updates=20)
    base.update(overrides)
    return HParams.create(**base)


def _gpu_preset(name: str, description: str, **changes) -> ConvergencePreset:
    """The GPU presets' shared set-up: MJX Warp, 128 envs per agent, 400 updates, 10 seeds x ten demos."""
    fields = dict(
        env=_gpu_env(),
        ppo=_gpu_ppo(128, 400, 256),
        hp=_gpu_hp(),
        criteria=Criteria(eval_every=10, eval_episodes=32, patience=2),
        seeds=10,
        demos=tuple(range(10)),
        n_values=(20,),
        budget_updates=400,
        max_agents=110,
        paper_seed0=True,
        # A lone agent's 128 envs leave the GPU idle and each update costs a GPU's latency, not its
        # throughput: the solo agent steps 8x the envs per update, over half the unroll.
        solo_ppo=_gpu_ppo(1024, 400, 256, unroll=16),
    )
    fields.update(changes)
    return ConvergencePreset(name, description, **fields)


def _paper() -> ConvergencePreset:
    return _gpu_preset(
        "shaped-protocol",
        "the paper's protocol: M1 and ten M2 agents (one demonstration each, N = 20), 10 seeds each; "
        "seed 0 alone is the paper's one-agent-per-setting run",
    )


def _full() -> ConvergencePreset:
    return _gpu_preset(
        "shaped-n-sweep",
        "10 seeds x {M1, ten demonstrations} x N in {1, 5, 10, 20}: 410 agents on one GPU",
        n_values=(1, 5, 10, 20),
        max_agents=410,  # one program: 52,480 envs, a batch MJX Warp is efficient at
    )


def _strategies() -> ConvergencePreset:
    return _gpu_preset(
        "shaped-strategies",
        "the paper's strategy against recompute, recompute+dapg, sil and reset (and M1), "
        "5 seeds x ten demonstrations, N = 20",
        seeds=5,
        max_agents=255,  # one program: M1 and the five strategies x ten demos x 5 seeds
        solo=False,
        brax=False,
        paper_seed0=False,
        strategies=("paper", "recompute", "recompute+dapg", "paper+sil", "paper+reset"),
        # The reverse curriculum may move back at most N times: at HParams' default of 10 demo steps
        # a move, N = 20 reaches 200 steps back from installation, 3 % of a 5,800-7,900-step demo.
        # 320 a move can cover the whole demo (6,400 steps) within N; each demo start is drawn from
        # the last move's span (reset_window), not one state for the whole rollout.
        hp=_gpu_hp(reset_step=320, reset_window=320),
    )


def _paper_task_preset(name: str, description: str, **changes) -> ConvergencePreset:
    """The paper's own task (`EnvConfig.paper`: 21-number state, sparse rewards, 3000-step episodes) on
    MJX Warp: 128 envs x 32 steps per agent, gamma 0.99 as the paper, 10 seeds x ten demos, N = 20.

    Evals are as long as an episode (3000 steps), so they come every 20 updates on 16 start states."""
    fields = dict(
        env=EnvConfig.paper(backend="mjx", mjx_impl="warp"),
        ppo=_gpu_ppo(128, 500, 256),
        hp=_gpu_hp(gamma=0.99),
        criteria=Criteria(eval_every=20, eval_episodes=16, patience=2),
        budget_updates=500,
        max_agents=210,
        solo=False,
        brax=False,
    )
    fields.update(changes)
    return _gpu_preset(name, description, **fields)


def _paper_task() -> ConvergencePreset:
    return _paper_task_preset(
        "paper-task",
        "the paper's protocol on the paper's task: M1 and ten M2 agents (one demonstration each, "
        "N = 20), 10 seeds each; seed 0 alone is the paper's one-agent-per-setting run",
    )


def _paper_task_strategies() -> ConvergencePreset:
    return _paper_task_preset(
        "paper-task-strategies",
        "the paper's task: M1, the paper's strategy (N = 20) and the adaptive reverse-then-forward "
        "curriculum from demo states with the demo rows in every batch (recompute+dapg+reset, N = 500), "
        "10 seeds x ten demonstrations, in one program",
        # Without demo rows in the batch the frontier stalled 5 % back from installation on a CPU
        # run of demo 0 (success from it about 0.2 for 200 updates); with them it walked back 44 %.
        strategies=("paper", "recompute+dapg+reset"),
        strategy_n=(("recompute+dapg+reset", 500),),
        # A demo is 5,800-7,900 steps: 320 steps a move covers it in about 20 moves. The task's own
        # episodes last 3000 steps and a curriculum episode a few hundred, so most auto-resets go to
        # the frontier (reset_fraction 0.9) for a fair share of the envs to be there at any time.
        hp=_gpu_hp(
            gamma=0.99,
            reset_fraction=0.9,
            reset_threshold=0.5,
            reset_min_episodes=16,
            reset_step=320,
            reset_window=320,
            reset_horizon=200,
            reset_forward=50,
        ),
        budget_minutes=5.0,
    )


def _paper_task_fidelity() -> ConvergencePreset:
    return _paper_task_preset(
        "paper-task-fidelity",
        "the paper's batch shape on the paper's task (one env x 4000 steps an epoch, Spinning Up's PPO): "
        "M1 and M2 with each of the ten demonstrations (N = 20), 5 seeds each, reward against epoch",
        # The ``paper`` training preset's learner: the paper's batch shape and Spinning Up's settings.
        ppo=dataclasses.replace(training.preset("paper").ppo, num_updates=150),
        hp=training.preset("paper").hp,
        criteria=Criteria(eval_every=10, eval_episodes=8, patience=2),
        seeds=5,
        budget_updates=150,
        budget_minutes=6.0,
        max_agents=55,
    )


def _paper_task_cpu() -> ConvergencePreset:
    # Every code path of the paper-task presets in about a minute on a 2-core CPU (run in CI):
    # the paper's observation and rewards, the paper's strategy and the curriculum with its horizon.
    # Episodes are cut to 60 steps so that some end; it converges nothing.
    return _paper_task_preset(
        "paper-task-cpu",
        "the paper-task pipeline on a 2-core CPU: 2 seeds x {M1, 2 demos x (paper N2, curriculum N4)}",
        env=EnvConfig.paper(backend="c", max_steps=60),
        ppo=PPOConfig(
            num_envs=4, unroll_length=8, num_minibatches=2, num_epochs=2, num_updates=4, demo_slot=16
        ),
        hp=_gpu_hp(gamma=0.99, reset_fraction=0.9, reset_min_episodes=1, reset_step=320, reset_horizon=20),
        criteria=Criteria(eval_every=2, eval_episodes=2, patience=1),
        seeds=2,
        demos=(0, 1),
        n_values=(2,),
        budget_updates=4,
        max_agents=10,
        strategies=("paper", "reset"),
        strategy_n=(("reset", 4),),
    )


def _paper_task_n_sweep() -> ConvergencePreset:
    return _paper_task_preset(
        "paper-task-n-sweep",
        "the paper's task: M1 and the paper's strategy with each demonstration at N in {1, 5, 10, 20}, "
        "5 seeds each, in one program",
        seeds=5,
        n_values=(1, 5, 10, 20),
        max_agents=205,
    )


def _paper_task_curriculum_cpu() -> ConvergencePreset:
    # What a 2-core CPU can measure of the paper's task: one demonstration, two seeds, M1 against the
    # paper's strategy, the curriculum alone and the curriculum with the demo rows in every batch.
    # 64 envs x 32 steps (410 K env steps per agent in 200 updates), evals of the full 3000 steps.
    base = _paper_task_strategies()
    return dataclasses.replace(
        base,
        name="paper-task-curriculum-cpu",
        description="the paper's task on a 2-core CPU: M1, the paper's strategy, the curriculum and the "
        "curriculum with demo rows, demonstration 0, 2 seeds, 200 updates",
        env=EnvConfig.paper(backend="c"),
        ppo=dataclasses.replace(base.ppo, num_envs=64, num_updates=200),
        criteria=Criteria(eval_every=50, eval_episodes=8, patience=2),
        seeds=2,
        demos=(0,),
        budget_updates=200,
        budget_minutes=None,
        max_agents=8,
        paper_seed0=False,
        strategies=("paper", "reset", "recompute+dapg+reset"),
        strategy_n=(("reset", 200), ("recompute+dapg+reset", 200)),
    )


PRESETS = {
    "shaped-cpu-quick": _cpu_quick,
    "shaped-cpu-peers": _cpu,
    "shaped-protocol": _paper,
    "shaped-n-sweep": _full,
    "shaped-strategies": _strategies,
    "paper-task": _paper_task,
    "paper-task-strategies": _paper_task_strategies,
    "paper-task-fidelity": _paper_task_fidelity,
    "paper-task-cpu": _paper_task_cpu,
    "paper-task-n-sweep": _paper_task_n_sweep,
    "paper-task-curriculum-cpu": _paper_task_curriculum_cpu,
}


# The shaped presets' earlier names, read only from result files written under them.
RECORDED_NAMES = {
    "cpu-quick": "shaped-cpu-quick",
    "cpu": "shaped-cpu-peers",
    "paper": "shaped-protocol",
    "full": "shaped-n-sweep",
    "strategies": "shaped-strategies",
}


def preset(name: str) -> ConvergencePreset:
    if name not in PRESETS:
        raise ValueError(f"unknown convergence preset {name!r}: choose one of {', '.join(PRESETS)}")
    return PRESETS[name]()


def recorded_preset(name: str) -> ConvergencePreset:
    """The preset a result file names, under its current name or an earlier one."""
    return preset(RECORDED_NAMES.get(name, name))


# ---------------------------------------------------------------------------------------------------
# Running winjax.


def agent_hparams(p: ConvergencePreset, settings: Sequence[Setting]) -> list[HParams]:
    import jax.numpy as jnp

    out = []
    for s in settings:
        n = 0 if s.demo is None else s.n
        out.append(
            p.hp.replace(
                demo_updates=jnp.asarray(n, jnp.int32), demo_index=jnp.asarray(s.demo or 0, jnp.int32)
            )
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

    demo_set = load_demos(BUNDLED_DIR, env, p.ppo, p.hp)
    if max(p.demos) >= demo_set.num_demos:
        raise ValueError(f"preset {p.name} uses demo {max(p.demos)} but {demo_set.num_demos} are bundled")
    return demo_set


def eval_curves(evals: list[dict], agents: int) -> dict[str, np.ndarray]:
    """Eval rows into arrays ``[agents, evals]`` per metric (plus the update of each eval)."""
    updates = sorted({r["update"] for r in evals})
    index = {u: i for i, u in enumerate(updates)}
    out = {"update": np.asarray(updates, np.int64)}
    for key in ("success_rate", "task_return", "episode_return", "pickup_rate", "collision_rate"):
        arr = np.full((agents, len(updates)), np.nan)
        for r in evals:
            v = r.get(key)
            arr[r["seed"], index[r["update"]]] = np.nan if v is None else v
        out[key] = arr
    return out


def run_group(
    env, p: ConvergencePreset, hps: list[HParams], demos, seed: int, progress: bool, programs=None, log=print
) -> dict:
    """One compiled program over ``len(hps)`` agents; returns their eval curves and the clock."""
    from winjax.ppo.config import stack_hparams
    from winjax.ppo.driver import train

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
    curves = eval_curves(result.evals, len(hps))
    timing = result.history["timing"]
    # The clock at each eval: training and eval seconds so far (compiles apart).
    clock = np.cumsum([t["chunk_s"] + t["eval_s"] for t in timing])
    steps_rate = [t["env_steps_per_s"] for t in timing]
    metrics = result.history["updates"]
    return {
        "curves": curves,
        "clock_s": clock,
        "compile_s": result.compile_s,
        "total_s": total_s,
        "updates": result.updates,
        "stop_reason": result.stop_reason,
        "env_steps_per_s": float(np.median(steps_rate[1:] or steps_rate)) if steps_rate else math.nan,
        "update_rows": metrics,
    }


def _m1_wall_curve(w: dict, steps_per_update: int) -> dict | None:
    """M1's mean eval success rate against its group's clock (compile included) and env steps: the
    curve the peers' are drawn against. Every agent of a group shares its clock."""
    for g in w["groups"]:
        rows = [r for r, a in enumerate(g["agents"]) if w["agents"][a][0].demo is None]
        if rows and len(g["clock_s"]):
            success = np.asarray(g["curves"]["success_rate"], float)[rows]
            n = min(success.shape[1], len(g["clock_s"]))
            return {
                "env_steps": (np.asarray(g["curves"]["update"][:n]) * steps_per_update).tolist(),
                "wall_s_with_compile": (np.asarray(g["clock_s"][:n]) + g["compile_s"]).tolist(),
                "success_rate": np.nanmean(success[:, :n], axis=0).tolist(),
                "agents": len(rows),
            }
    return None


def _chunk_line(info, p: ConvergencePreset) -> str:
    rates = [r["success_rate"] for r in info.evals if r.get("success_rate") is not None]
    done = sum(r >= p.criteria.success_rate for r in rates)
    return (
        f"winjax: update {info.updates}/{p.budget_updates}, {info.steps_per_s:,.0f} env steps/s, "
        f"success mean {np.mean(rates) if rates else math.nan:.2f}, {done}/{len(rates)} agents at threshold "
        f"(chunk {info.chunk_s:.1f}s, eval {info.eval_s:.1f}s, compiles so far {info.compile_s:.1f}s)"
    )


def _pad(items: list, size: int) -> tuple[list, int]:
    return items + [items[-1]] * (size - len(items)), len(items)


WARP_CONTACTS_PER_ENV = 24


def warp_sized(p: ConvergencePreset) -> EnvConfig:
    """The preset's env, with MJX Warp's contact buffer sized for the largest batch one program steps.

    Warp allocates contacts for all worlds of a call together (`EnvConfig.warp_naconmax`): a group
    steps ``max_agents * num_envs`` worlds in training and ``max_agents * eval_episodes`` in evals.
    """
    worlds = min(p.max_agents, p.agents) * max(p.ppo.num_envs, p.criteria.eval_episodes)
    return warp_sized_for(p.env, worlds)


def warp_sized_for(e: EnvConfig, worlds: int) -> EnvConfig:
    """``e`` with MJX Warp's contact buffer sized for ``worlds`` worlds stepped in one call (other
    backends, and a buffer already sized, unchanged)."""
    if e.backend != "mjx" or e.mjx_impl != "warp" or e.warp_naconmax is not None:
        return e
    return dataclasses.replace(e, warp_naconmax=WARP_CONTACTS_PER_ENV * worlds)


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
    names = {st: dataclasses.replace(p.ppo, demo_strategy=st).demo_strategies for st in p.strategies}
    union = union_strategy(list(names.values()))
    hps = [hparams_for(hp, names[s.strategy], union) for hp, (s, _) in zip(hps, agents, strict=True)]
    ppo = dataclasses.replace(p.ppo, demo_strategy=union)
    programs = ProgramCache()
    size = min(p.max_agents, len(agents))
    label = "+".join(union)
    for start in range(0, len(agents), size):
        members = list(range(start, min(start + size, len(agents))))
        chunk, real = _pad([hps[i] for i in members], size)
        log(f"winjax: {label}: agents {members[0]}-{members[-1]} of {len(agents)} ({size} per program)")
        g = run_group(
            env, dataclasses.replace(p, ppo=ppo), chunk, demos, seed + members[0], progress, programs, log
        )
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


def agent_times(p: ConvergencePreset, run: dict) -> list[dict]:
    """Per agent and criterion: time to threshold in updates, env steps and seconds (or censored)."""
    per_update = p.ppo.env_steps_per_update
    out = []
    for g in run["groups"]:
        curves, clock = g["curves"], g["clock_s"]
        updates = curves["update"]
        demo_rows = np.zeros((len(g["agents"]), max(g["updates"], 1)), np.int64)
        for r in g["update_rows"]:
            demo_rows[r["seed"], r["update"]] = r.get("demo_rows") or 0
        demo_cum = np.cumsum(demo_rows, axis=1)
        for row, agent in enumerate(g["agents"]):
            setting, seed = run["agents"][agent]
            times = {}
            for crit in p.criteria.thresholds():
                i = stats.first_sustained(
                    curves[crit["metric"]][row], crit["threshold"], p.criteria.patience, crit["strict"]
                )
                reached = i is not None
                # Censored at the last update observed: the budget, or where the group stopped (a
                # wall-clock budget, or every agent meeting the primary criterion).
                u = int(updates[i]) if reached else int(g["updates"])
                wall = float(clock[i]) if reached else float(clock[-1]) if len(clock) else math.nan
                times[crit["name"]] = {
                    "reached": reached,
                    "updates": u,
                    "env_steps": u * per_update,
                    # Demo rows take slot places of simulated rows; counted on top, as the samples seen.
                    "env_steps_plus_demo": u * per_update
                    + int(demo_cum[row, min(u, demo_cum.shape[1]) - 1] if u else 0),
                    "wall_s": wall,
                    "wall_s_with_compile": wall + g["compile_s"],
                }
            out.append(
                {
                    "agent": agent,
                    "setting": setting.name,
                    "demo": setting.demo,
                    "n": setting.n,
                    "strategy": setting.strategy,
                    "seed": seed,
                    "times": times,
                }
            )
    return out


# ---------------------------------------------------------------------------------------------------
# Statistics of a run.


def _censored(rows: list[dict], crit: str, unit: str) -> stats.Censored:
    return stats.Censored.of(
        [r["times"][crit][unit] if r["times"][crit]["reached"] else None for r in rows],
        [r["times"][crit][unit] for r in rows],
    )


def _strategy_summary(times: list[dict], crit: str, unit: str, base: stats.Censored) -> dict:
    """Per demo strategy and N: all its M2 runs pooled over demonstrations, against M1 and ``paper``.

    Also the per-demonstration verdicts against M1 (how many demonstrations make it faster, on par,
    slower) and against ``paper`` with the same demonstration and N.
    """
    m2 = [r for r in times if r["demo"] is not None]
    out = {}
    for st in sorted({r["strategy"] for r in m2}):
        for n in sorted({r["n"] for r in m2 if r["strategy"] == st}):
            rows = [r for r in m2 if r["strategy"] == st and r["n"] == n]
            pooled = _censored(rows, crit, unit)
            entry = {"summary": stats.summarize(pooled), "vs_M1": stats.speedup(base, pooled)}
            # The paper's strategy at the same N, else at its own largest N (a curriculum runs at an
            # N of its own: it is compared with the paper's strategy as the paper ran it).
            paper = [r for r in m2 if r["strategy"] == "paper" and r["n"] == n]
            if not paper:
                paper_ns = [r["n"] for r in m2 if r["strategy"] == "paper"]
                paper = [r for r in m2 if r["strategy"] == "paper" and paper_ns and r["n"] == max(paper_ns)]
            if st != "paper" and paper:
                entry["vs_paper"] = stats.speedup(_censored(paper, crit, unit), pooled)
            per_demo = {}
            for d in sorted({r["demo"] for r in rows}):
                mine = _censored([r for r in rows if r["demo"] == d], crit, unit)
                v = {"vs_M1": stats.verdict(stats.speedup(base, mine)["ci"])}
                theirs = [r for r in paper if r["demo"] == d]
                if st != "paper" and theirs:
                    v["vs_paper"] = stats.verdict(stats.speedup(_censored(theirs, crit, unit), mine)["ci"])
                per_demo[d] = v
            entry["per_demo"] = per_demo
            entry["counts_vs_M1"] = {
                k: sum(1 for v in per_demo.values() if v["vs_M1"] == k)
                for k in ("faster", "on par", "slower")
            }
            out[f"{st} N{n}"] = entry
    return out


def analyse(p: ConvergencePreset, times: list[dict], unit: str = "env_steps") -> dict:
    """Per setting and criterion: summaries; per M2 setting: speed-up over M1, P(improvement), verdict."""
    by_setting: dict[str, list[dict]] = {}
    for r in times:
        by_setting.setdefault(r["setting"], []).append(r)
    out = {"unit": unit, "settings": {}, "verdicts": {}, "seed0": {}}
    for crit in p.criteria.thresholds():
        name = crit["name"]
        base = _censored(by_setting["M1"], name, unit)
        per = {}
        for setting, rows in by_setting.items():
            c = _censored(rows, name, unit)
            entry = {"summary": stats.summarize(c)}
            if setting != "M1":
                entry["speedup_iqm"] = stats.speedup(base, c, stats.iqm)
                entry["speedup_median"] = stats.speedup(base, c, stats.median)
                entry["p_improvement"] = stats.probability_of_improvement(base, c)
                entry["verdict"] = stats.verdict(entry["speedup_iqm"]["ci"])
            per[setting] = entry
        out["settings"][name] = per
        counts = {}
        for entry in per.values():
            if "verdict" in entry:
                counts[entry["verdict"]] = counts.get(entry["verdict"], 0) + 1
        out["verdicts"][name] = counts
        out.setdefault("strategies", {})[name] = _strategy_summary(times, name, unit, base)
        if p.paper_seed0:
            # The paper's protocol: one run per setting; faster/slower by at least one eval interval.
            seed0 = {r["setting"]: r for r in times if r["seed"] == 0}
            t1 = seed0["M1"]["times"][name]
            step = p.criteria.eval_every * (p.ppo.env_steps_per_update if unit == "env_steps" else 1)
            v = {}
            for setting, r in seed0.items():
                if setting == "M1":
                    continue
                t2 = r["times"][name]
                if not (t1["reached"] or t2["reached"]):
                    v[setting] = "on par"
                elif t2[unit] + step <= t1[unit] and t2["reached"]:
                    v[setting] = "faster"
                elif t1[unit] + step <= t2[unit] and t1["reached"]:
                    v[setting] = "slower"
                else:
                    v[setting] = "on par"
            out["seed0"][name] = {
                "verdicts": v,
                "counts": {k: sum(1 for x in v.values() if x == k) for k in ("faster", "on par", "slower")},
            }
    return out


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


# The peers in the report: brax's PPO (on winjax's env), PyBullet + SB3 (the paper's stack), and SB3 on
# winjax's physics.
PEERS = ("brax", "pybullet", "sb3_winjax")


def run_pybullet(p: ConvergencePreset, log=print) -> dict:
    """The paper's own stack (PyBullet + Stable-Baselines3 PPO) on this CPU, if installed (extra ``peers``)."""
    try:
        pybullet = peers.load("pybullet")
    except ImportError as e:
        return {"skipped": str(e)}
    c = p.criteria
    res = pybullet.train(
        budget_s=p.pybullet_budget_s,
        seed=0,
        eval_every_steps=c.eval_every * p.ppo.env_steps_per_update,
        eval_episodes=c.eval_episodes,
        success_threshold=c.success_rate,
        patience=c.patience,
        max_steps=p.env.max_steps,
    )
    log(f"pybullet+sb3: {res.get('train_steps_per_s', math.nan):,.0f} env steps/s training")
    return _sb3_times(res, c)


def run_sb3_winjax(p: ConvergencePreset, log=print) -> dict:
    """SB3's PPO on winjax's own physics, with the PyBullet peer's task, settings and budget, if
    installed (extra ``peers``): beside PyBullet + SB3 it separates the simulator from the learner."""
    try:
        sb3_peer = peers.load("sb3")
    except ImportError as e:
        return {"skipped": str(e)}
    c = p.criteria
    res = sb3_peer.train(
        sb3_peer.peer_env_config(p.env.max_steps, p.env.scene),
        budget_s=p.pybullet_budget_s,
        seed=0,
        eval_every_steps=c.eval_every * p.ppo.env_steps_per_update,
        eval_episodes=c.eval_episodes,
        success_threshold=c.success_rate,
        patience=c.patience,
    )
    log(f"sb3+winjax physics: {res.get('train_steps_per_s', math.nan):,.0f} env steps/s training")
    return _sb3_times(res, c)


def _sb3_times(res: dict, c) -> dict:
    """An SB3 peer's record with the time to success as winjax's is defined (the first eval from
    which the criterion holds ``patience`` evals) and its training rate."""
    evals = res.get("evals") or []
    i = stats.first_sustained([e.get("success_rate") for e in evals], c.success_rate, c.patience)
    res["time_to_success"] = (
        None if i is None else {"env_steps": evals[i]["env_steps"], "wall_s": evals[i]["wall_s"]}
    )
    res["env_steps_per_s"] = res.get("train_steps_per_s")
    return res


# ---------------------------------------------------------------------------------------------------
# Report, files and the command line.


def _num(v, spec: str) -> str:
    """``v`` formatted, or ``-`` where there is no number (NaN, stored as None in the JSON)."""
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _f2(v) -> str:
    return _num(v, ".2f")


def _fmt_ci(x: dict, key: str) -> str:
    """``value [low, high]``; one run has no interval."""
    lo, hi = x[key + "_ci"]
    return f"{_num(x[key], ',.0f')} [{_num(lo, ',.0f')}, {_num(hi, ',.0f')}]"


def report(p: ConvergencePreset, results: dict) -> str:
    lines = [f"# convergence {p.name} on {results['device']} ({results['date']})"]
    a = results["analysis"]
    for crit, per in a["settings"].items():
        lines.append(f"\n## time to threshold '{crit}' in {a['unit']} (IQM / median with 95% CI; censored)")
        lines.append(
            f"{'setting':<26} {'reached':>8} {'IQM':>30} {'median':>30} {'speed-up':>22} {'P(impr.)':>9}"
        )
        for setting, e in per.items():
            s = e["summary"]
            row = f"{setting:<26} {s['reached']:>3}/{s['n']:<4} {_fmt_ci(s, 'iqm'):>30} {_fmt_ci(s, 'median'):>30}"
            if "speedup_iqm" in e:
                sp = e["speedup_iqm"]
                row += f" {_f2(sp['ratio']):>6} [{_f2(sp['ci'][0])}, {_f2(sp['ci'][1])}] {_f2(e['p_improvement']['p']):>8}"
                row += f"  {e['verdict']}"
            lines.append(row)
        if a["verdicts"].get(crit):
            lines.append(f"verdicts over seeds: {a['verdicts'][crit]}")
        strat = a.get("strategies", {}).get(crit, {})
        if len({k.rsplit(" N", 1)[0] for k in strat}) > 1:
            lines.append("strategies (M2 runs pooled over demonstrations; speed-up = IQM ratio, 95% CI):")
            for k, e in strat.items():
                sp = e["vs_M1"]
                row = f"  {k:<24} vs M1 {_f2(sp['ratio']):>5} [{_f2(sp['ci'][0])}, {_f2(sp['ci'][1])}]"
                if "vs_paper" in e:
                    sq = e["vs_paper"]
                    row += f"  vs paper {_f2(sq['ratio']):>5} [{_f2(sq['ci'][0])}, {_f2(sq['ci'][1])}]"
                row += f"  per demo vs M1 {e['counts_vs_M1']}"
                lines.append(row)
        if crit in a.get("seed0", {}):
            lines.append(f"the paper's one-seed protocol (seed 0): {a['seed0'][crit]['counts']}")
    if results.get("curriculum"):
        lines.append("\n## the reverse-then-forward curriculum (median over seeds)")
        lines += curriculum_lines(results["curriculum"])
    if "winjax" not in results:  # a partial file: the run was cut before its last group ended
        lines.append(f"\npartial results: settings done {len(results.get('settings_done', []))}")
        return "\n".join(lines)
    w = results["winjax"]
    lines.append(
        f"\nwinjax: {w['agents']} agents in {w['groups_run']} group(s) of one program, compile {w['compile_s']:.1f}s, "
        f"run {w['run_s']:.1f}s, {w['env_steps_per_s']:,.0f} env steps/s (all agents, learning included)"
        + (f"; MJX Warp kernel build {w['warp_build_s']:.1f}s before it" if w.get("warp_build_s") else "")
    )
    if "solo" in results:
        lines.append(_solo_line(results["solo"]))
    for peer in PEERS:
        if peer in results:
            r = results[peer]
            if "skipped" in r:
                lines.append(f"{peer}: skipped: {r['skipped']}")
            else:
                rate = r.get("env_steps_per_s") or math.nan
                when = r.get("time_to_success") or "never (censored at the budget)"
                lines.append(f"{peer}: {rate:,.0f} env steps/s, time to success: {when}")
                ratio = peer_ratio(results, peer)
                if ratio:
                    lines.append(f"  {ratio['text']}")
    return "\n".join(lines)


def peer_ratio(results: dict, peer: str) -> dict | None:
    """How much sooner winjax reached success than ``peer`` in wall-clock, from a results dict.

    winjax's time is its lone agent's (``solo``) where there is one, else the base seed's M1 agent's,
    compile included; brax's includes its compile; the SB3 peers' is their training time. A peer that
    never reached it gives a lower bound (its censored time). None where winjax never reached it.
    """
    solo = results.get("solo") or {}
    mine, who = None, ""
    if (solo.get("time_to_success") or {}).get("reached"):
        mine, who = solo["time_to_success"]["wall_s_with_compile"], "lone agent"
    else:
        base = results.get("base_seed", 0)
        for a in results.get("agents", []):
            t = a["times"].get("success", {})
            if a["setting"] == "M1" and a["seed"] == base and t.get("reached"):
                mine, who = t["wall_s_with_compile"], f"M1 seed {base}"
                break
    r = results.get(peer) or {}
    if mine is None or "skipped" in r:
        return None
    t = r.get("time_to_success")
    if t:
        theirs, bound = t.get("wall_s_with_compile", t.get("wall_s")), False
    else:
        theirs, bound = r.get("total_s") or r.get("wall_s"), True
    if not theirs:
        return None
    x = theirs / mine
    text = (
        f"winjax ({who}, {mine:.1f}s incl. compile) {'at least ' if bound else ''}{x:.1f}x sooner than "
        f"{peer} ({theirs:.1f}s{', censored' if bound else ''})"
    )
    return {"ratio": x, "lower_bound": bound, "winjax_s": mine, "peer_s": theirs, "text": text}


def write_json(path: str, data: dict) -> None:
    """Written whole or not at all, in the one result schema (`winjax.bench.provenance.write_result`)."""
    provenance.write_result(path, data)


def _finite(x):
    """NaN and inf as None, so the JSON is valid everywhere."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    return x


def _provenance(p: ConvergencePreset, seed: int) -> dict:
    """What every results file starts with: provenance, preset, base seed and criteria."""
    return {
        **provenance.stamp("convergence"),
        "preset": p.name,
        "base_seed": seed,
        "criteria": dict(
            dataclasses.asdict(p.criteria),
            thresholds=p.criteria.thresholds(),
            time_to_threshold="the first eval from which the criterion holds for `patience` consecutive "
            "evals; runs that never reach it are censored at the budget",
        ),
    }


def run(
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
        **_provenance(p, seed),
        "description": p.description,
        "config": {
            "env": dataclasses.asdict(p.env),
            "ppo": dataclasses.asdict(p.ppo),
            "hp": hparams_to_json(p.hp),
            "seeds": p.seeds,
            "demos": list(p.demos),
            "n_values": list(p.n_values),
            "budget_updates": p.budget_updates,
            "budget_minutes": p.budget_minutes,
            "max_agents": p.max_agents,
        },
    }
    t0 = time.perf_counter()

    def partial(w):
        if out_dir:
            t = agent_times(p, w)
            done = {r["setting"] for r in t}
            write_json(
                os.path.join(out_dir, f"convergence_{p.name}.partial.json"),
                _finite(
                    dict(
                        results,
                        agents=t,
                        settings_done=sorted(done),
                        analysis=analyse(p, t) if "M1" in done else None,
                    )
                ),
            )

    w = run_winjax(p, seed, progress, log, on_group=partial)
    times = agent_times(p, w)
    groups = w["groups"]
    n_steps = sum(g["updates"] * p.ppo.env_steps_per_update * len(g["agents"]) for g in groups)
    run_s = sum(g["clock_s"][-1] for g in groups if len(g["clock_s"]))
    results["winjax"] = {
        "agents": len(w["agents"]),
        "groups_run": len(groups),
        "compile_s": sum(g["compile_s"] for g in groups),
        "warp_build_s": w["warmup_s"],
        "run_s": run_s,
        "total_s": sum(g["total_s"] for g in groups),
        "env_steps_per_s": n_steps / run_s if run_s else math.nan,
        "groups": [
            {
                k: g[k]
                for k in (
                    "agents",
                    "strategy",
                    "compile_s",
                    "total_s",
                    "updates",
                    "stop_reason",
                    "env_steps_per_s",
                )
            }
            for g in groups
        ],
    }
    results["winjax"]["m1_curve"] = _m1_wall_curve(w, p.ppo.env_steps_per_update)
    results["agents"] = times
    results["analysis"] = analyse(p, times)
    results["analysis_updates"] = analyse(p, times, "updates")
    results["curves"] = _setting_curves(w, p)
    results["demo_diagnostics"] = _demo_diagnostics(w)
    results["curriculum"] = _curriculum(w)
    final_json = os.path.join(out_dir, f"convergence_{p.name}.json") if out_dir else None
    if final_json:
        # Written before the solo agent and the peers run, so one that fails or overruns loses
        # nothing of the agents' results.
        write_json(final_json, _finite(results))
    if p.solo:
        results["solo"] = run_solo(p, seed, progress, log)
        if final_json:
            write_json(final_json, _finite(results))
    if peers and p.brax:
        try:
            results["brax"] = run_brax(p, w["env"], log)
        except Exception as e:  # a peer failing must not lose winjax's results
            results["brax"] = {"skipped": f"{type(e).__name__}: {e}"}
    if peers and p.pybullet_budget_s:
        results["pybullet"] = run_pybullet(p, log)
        results["sb3_winjax"] = run_sb3_winjax(p, log)
    results["wall_s_total"] = time.perf_counter() - t0
    ratios = {k: peer_ratio(results, k) for k in PEERS if k in results}
    if any(ratios.values()):
        results["peer_ratios"] = {k: v for k, v in ratios.items() if v}
    results = _finite(results)
    if out_dir:
        from winjax.bench import plots

        os.makedirs(out_dir, exist_ok=True)
        write_json(os.path.join(out_dir, f"convergence_{p.name}.json"), results)
        partial_path = os.path.join(out_dir, f"convergence_{p.name}.partial.json")
        if os.path.exists(partial_path):
            os.remove(partial_path)
        results["plots"] = plots.plot_all(results, out_dir, p.name)
    log(report(p, results))
    return results


def _solo_line(s: dict) -> str:
    return (
        f"solo agent ({s['setting']}): compile {s['compile_s']:.1f}s, kernel build "
        f"{s.get('warp_build_s') or 0:.1f}s, {s['env_steps_per_s']:,.0f} env steps/s; success after "
        f"{s['time_to_success']}"
    )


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
        **_provenance(p, seed),
        "env": dataclasses.asdict(p.env),
        "solo": run_solo(p, seed, progress, log),
    }
    log(_solo_line(results["solo"]))
    if brax:
        from winjax.env import make_env

        lone = p.solo_ppo or p.ppo
        env = make_env(warp_sized_for(p.env, max(lone.num_envs, p.criteria.eval_episodes)))
        try:
            results["brax"] = run_brax(p, env, log)
        except Exception as e:  # a peer failing must not lose winjax's results
            results["brax"] = {"skipped": f"{type(e).__name__}: {e}"}
        ratio = peer_ratio(results, "brax")
        if ratio:
            results["peer_ratios"] = {"brax": ratio}
            log(ratio["text"])
    results = _finite(results)
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
        name = f"convergence_{p.name}_solo{'_brax' if brax else ''}.json"
        write_json(os.path.join(out_dir, name), results)
    return results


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


def _setting_curves(w: dict, p: ConvergencePreset) -> dict:
    """Per setting: mean success rate and task return over seeds with 95 % bands, against env steps.

    Groups stop at the threshold; their last eval is carried forward to the budget so every seed
    contributes at every point.
    """
    n_points = p.budget_updates // p.criteria.eval_every
    grid = (np.arange(1, n_points + 1) * p.criteria.eval_every).astype(int)
    per_agent = {}
    for g in w["groups"]:
        upd = g["curves"]["update"]
        for row, agent in enumerate(g["agents"]):
            vals = {}
            for key in ("success_rate", "task_return"):
                y = g["curves"][key][row]
                idx = np.searchsorted(upd, grid, side="right") - 1
                vals[key] = (
                    np.where(idx >= 0, y[np.clip(idx, 0, len(y) - 1)], np.nan) if len(y) else grid * np.nan
                )
            per_agent[agent] = vals
    out = {
        "updates": grid.tolist(),
        "env_steps": (grid * p.ppo.env_steps_per_update).tolist(),
        "settings": {},
    }
    for s in w["settings"]:
        ids = [i for i, (st, _) in enumerate(w["agents"]) if st == s]
        entry = {}
        for key in ("success_rate", "task_return"):
            arr = np.stack([per_agent[i][key] for i in ids])
            mean, lo, hi = stats.mean_band(arr)
            entry[key] = {"mean": mean.tolist(), "low": lo.tolist(), "high": hi.tolist()}
        out["settings"][s.name] = entry
    return out


def _demo_diagnostics(w: dict) -> dict:
    """Per setting: the learner's demo-row statistics over the updates where demos were active."""
    keys = (
        "demo_ratio",
        "demo_clip_frac",
        "demo_abs_adv",
        "demo_abs_adv_raw",
        "demo_adv_mean",
        "demo_adv_raw_mean",
        "demo_ratio_q10",
        "demo_ratio_q50",
        "demo_ratio_q90",
        "demo_clip_frac_start",
        "demo_grad_share",
    )
    out = {}
    for g in w["groups"]:
        for r in g["update_rows"]:
            if not r.get("demo_active"):
                continue
            setting, _ = w["agents"][g["agents"][r["seed"]]]
            d = out.setdefault(setting.name, {k: [] for k in keys} | {"update": []})
            d["update"].append(r["update"])
            for k in keys:
                d[k].append(r.get(k))
    return out


def _curriculum(w: dict) -> dict:
    """Per setting of the ``reset`` strategy, per update, over its seeds: the frontier as a fraction
    of the demo walked back (median and quartiles), success from the frontier, the share of the
    seeds in the forward phase, and p_k. Empty without the strategy."""
    lengths = w.get("demo_starts")
    rows: dict[str, dict[int, list[dict]]] = {}
    for g in w["groups"]:
        for r in g["update_rows"]:
            setting, _ = w["agents"][g["agents"][r["seed"]]]
            if setting.demo is None or "reset" not in setting.strategy.split("+"):
                continue
            rows.setdefault(setting.name, {}).setdefault(r["update"], []).append(r)
    out = {}
    for name, by_update in rows.items():
        demo = next(s.demo for s in w["settings"] if s.name == name)
        span = max(int(lengths[demo]) - 1, 1) if lengths is not None else None
        d = {k: [] for k in ("update", "frontier_q25", "frontier_q50", "frontier_q75", "frontier_rate")}
        d |= {"forward_share": [], "probability": [], "demo_steps": span}
        for u in sorted(by_update):
            rs = by_update[u]
            back = np.asarray([r.get("reset_back") or 0 for r in rs], float)
            frac = np.minimum(back / span, 1.0) if span else back
            q = np.quantile(frac, [0.25, 0.5, 0.75])
            d["update"].append(u)
            d["frontier_q25"].append(float(q[0]))
            d["frontier_q50"].append(float(q[1]))
            d["frontier_q75"].append(float(q[2]))
            d["frontier_rate"].append(float(np.mean([r.get("reset_frontier_rate") or 0.0 for r in rs])))
            d["forward_share"].append(float(np.mean([(r.get("reset_forward") or -1) >= 0 for r in rs])))
            d["probability"].append(float(np.mean([r.get("reset_probability") or 0.0 for r in rs])))
        out[name] = d
    return out


def curriculum_lines(curriculum: dict) -> list[str]:
    """The report's view of the curriculum: when the median seed's frontier reached the demo's first
    state, and when half the seeds had begun the forward phase."""
    lines = []
    for name, d in sorted(curriculum.items()):
        u = np.asarray(d["update"])
        reached = u[np.asarray(d["frontier_q50"]) >= 1.0]
        forward = u[np.asarray(d["forward_share"]) >= 0.5]
        at = lambda x: f"update {int(x[0])}" if len(x) else "never"  # noqa: E731
        last = d["frontier_q50"][-1] if d["frontier_q50"] else 0.0
        lines.append(
            f"  {name:<26} frontier at the demo's start: {at(reached)}; forward phase (half the seeds): "
            f"{at(forward)}; median frontier at the end {last:.0%} of the demo"
        )
    return lines


# ---------------------------------------------------------------------------------------------------
# Results of several runs of one preset (e.g. its strategies split over several processes) as one analysis.

_SAME_ACROSS_RUNS = ("preset", "criteria")
_SAME_CONFIG = ("env", "hp", "seeds", "demos", "n_values", "budget_updates", "max_agents")


def report_file(path: str) -> str:
    """The report of a results file, whole or partial (its preset's strategies as the file ran them)."""
    results = _load_results(path)
    for key in ("preset", "device", "date", "analysis", "agents"):
        if not results.get(key):
            raise ValueError(f"{path}: no {key!r} field: not a convergence result with an analysis")
    p = dataclasses.replace(recorded_preset(results["preset"]), strategies=_strategies_ran(results["agents"]))
    return report(p, results)


def _load_results(path: str) -> dict:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable results JSON ({e})") from e


def _strategies_ran(agents: list[dict]) -> tuple[str, ...]:
    """The demo strategies of a results file's M2 runs, in the order they ran (``paper`` if none)."""
    ran: list[str] = []
    for row in agents:
        if row["demo"] is not None and row["strategy"] not in ran:
            ran.append(row["strategy"])
    return tuple(ran) or ("paper",)


def merge_results(paths: Sequence[str], out_dir: str | None, log=print) -> dict:
    """Pools the agents of several result files of one preset and analyses them together.

    Each file must come from the same preset, criteria and configuration (learner strategy apart): a
    setting run in several files (M1 in each call, say) pools its runs as more seeds. Learning curves
    are per setting; one run in several files keeps the first file's curve. Writes
    ``convergence_<preset>.json`` (with ``sources``: each file's device, date and winjax block) and
    its plots to ``out_dir``, logs the report, and returns the merged results.
    """
    loaded = [(path, _load_results(path)) for path in paths]
    if len(loaded) < 2:
        raise ValueError(f"merging needs at least two result files, got {len(loaded)}")
    first_path, first = loaded[0]
    for path, r in loaded:
        for key in ("preset", "criteria", "config", "agents"):
            if key not in r:
                raise ValueError(f"{path}: no {key!r} field: not a finished convergence result")
        for key in _SAME_ACROSS_RUNS:
            if r[key] != first[key]:
                raise ValueError(f"{path}: {key} differs from {first_path}'s: {r[key]!r} vs {first[key]!r}")
        for key in _SAME_CONFIG:
            if r["config"].get(key) != first["config"].get(key):
                raise ValueError(f"{path}: config.{key} differs from {first_path}'s")
    devices = {r["device"] for _, r in loaded}
    if len(devices) > 1:
        log(
            f"winjax: warning: the files come from different devices ({', '.join(sorted(devices))}): "
            "compare wall-clock seconds within a file only"
        )
    # The same setting and base seed in two files is one set of runs twice (the same PRNG keys), not
    # more seeds: each part of a split run needs its own --seed.
    owner: dict[tuple, str] = {}
    for path, r in loaded:
        seed = r.get("base_seed", 0)  # files written before base_seed was recorded used the default
        for setting in sorted({row["setting"] for row in r["agents"]}):
            if (setting, seed) in owner:
                raise ValueError(
                    f"{path}: setting {setting} with base seed {seed} is also in {owner[setting, seed]}: the "
                    "same runs, not more seeds (give each part of a split run its own --seed)"
                )
            owner[setting, seed] = path
    times, seen = [], {}
    for i, (_, r) in enumerate(loaded):
        for row in r["agents"]:
            times.append(dict(row, source=i))
    p = dataclasses.replace(recorded_preset(first["preset"]), strategies=_strategies_ran(times))
    mine = json.loads(json.dumps(dataclasses.asdict(p.criteria)))  # tuples as the file has lists
    if {k: first["criteria"].get(k) for k in mine} != mine:
        raise ValueError(
            f"{first_path}: its criteria are not the {p.name} preset's of this version of winjax "
            f"({ {k: first['criteria'].get(k) for k in mine} } vs {mine})"
        )
    if "M1" not in {row["setting"] for row in times}:
        raise ValueError("none of the files has M1 runs: the speed-ups need them")
    with_curves = [r["curves"] for _, r in loaded if r.get("curves")]
    if not with_curves:
        raise ValueError("none of the files has learning curves (partial results only)")
    curves = {"updates": with_curves[0]["updates"], "env_steps": with_curves[0]["env_steps"], "settings": {}}
    diagnostics = {}
    for _, r in loaded:
        # A partial file (a run cut after some groups) has its agents' times but no curves.
        for name, c in (r.get("curves") or {"settings": {}})["settings"].items():
            seen.setdefault(name, 0)
            seen[name] += 1
            curves["settings"].setdefault(name, c)
        for name, d in (r.get("demo_diagnostics") or {}).items():
            diagnostics.setdefault(name, d)
    results = {
        **provenance.stamp("convergence", device=" / ".join(sorted(devices))),
        "versions": first["versions"],
        "preset": first["preset"],
        "description": first["description"] + f" (merged from {len(loaded)} runs)",
        "config": dict(first["config"], strategies=list(p.strategies)),
        "criteria": first["criteria"],
        "sources": [
            {
                "file": os.path.basename(path),
                "base_seed": r.get("base_seed", 0),
                "date": r["date"],
                "device": r["device"],
                "versions": r["versions"],
                "strategies": sorted({row["strategy"] for row in r["agents"] if row["demo"] is not None}),
                "partial": "curves" not in r,
                "winjax": r.get("winjax"),
            }
            for path, r in loaded
        ],
        "agents": times,
        "analysis": analyse(p, times),
        "analysis_updates": analyse(p, times, "updates"),
        "curves": curves,
        "curves_note": "a setting run in several files shows the first file's curve: "
        + ", ".join(f"{k} ({v} files)" for k, v in seen.items() if v > 1),
        "demo_diagnostics": diagnostics,
    }
    w = [r["winjax"] for _, r in loaded if r.get("winjax")]
    run_s = sum(x["run_s"] for x in w)
    results["winjax"] = {
        "agents": len(times),
        "groups_run": sum(x["groups_run"] for x in w),
        "compile_s": sum(x["compile_s"] for x in w),
        "warp_build_s": sum(x.get("warp_build_s") or 0.0 for x in w),
        "run_s": run_s,
        "env_steps_per_s": sum(x["env_steps_per_s"] * x["run_s"] for x in w) / run_s if run_s else math.nan,
    }
    results = _finite(results)
    if out_dir:
        from winjax.bench import plots

        os.makedirs(out_dir, exist_ok=True)
        write_json(os.path.join(out_dir, f"convergence_{p.name}.json"), results)
        results["plots"] = plots.plot_all(results, out_dir, p.name)
    log(report(p, results))
    return results
