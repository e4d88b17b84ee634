"""What an experiment runs: the criteria fixed before it, the settings it compares, and the named presets.

A `ConvergencePreset` is a training preset (`winjax.ppo.presets`: env, learner, hyperparameters) with the
experiment's axes: seeds, demonstrations, N values and strategies, the criteria and the budget. The
catalogue builds each from a training preset (`compose`) and states only what differs from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from winjax.env.config import EnvConfig
from winjax.ppo import presets as training
from winjax.ppo.config import PPOConfig
from winjax.ppo.hparams import HParams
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
        demo_retime: > 0: the demonstrations replayed at up to this fraction of the arm's speed
            limit (`winjax.demos.retime`), for every strategy; 0: as the person recorded them.
        variants: ``(name, ((hparam, value), ...))`` pairs: a strategy written ``composition@name``
            in ``strategies`` runs that composition with these `HParams` changes on top of ``hp`` (flat
            names), so settings of one strategy compare side by side in the same program.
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
    variants: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()
    demo_retime: float = 0.0

    def __post_init__(self):
        if not 0 <= self.demo_retime <= 1:
            raise ValueError(
                f"ConvergencePreset.demo_retime: expected a fraction in [0, 1], found {self.demo_retime}"
            )
        known = dict(self.variants)
        for st in self.strategies:
            _, _, variant = st.partition("@")
            if variant and variant not in known:
                raise ValueError(
                    f"ConvergencePreset.strategies: {st!r} names variant {variant!r}, which "
                    f"ConvergencePreset.variants does not define (it has {sorted(known) or 'none'})"
                )

    def composition(self, strategy: str) -> str:
        """The strategy composition a ``strategies`` entry runs (``recompute+reset@short``: ``recompute+reset``)."""
        return strategy.partition("@")[0]

    def hp_changes(self, strategy: str) -> dict[str, float]:
        """The `HParams` changes of a ``strategies`` entry's variant (none without ``@``)."""
        variant = strategy.partition("@")[2]
        return dict(dict(self.variants)[variant]) if variant else {}

    def settings(self) -> list[Setting]:
        own = dict(self.strategy_n)
        out = [Setting(None, 0, self.strategies[0])]
        for st in self.strategies:
            n = own.get(st, own.get(self.composition(st)))  # a variant runs at its composition's N
            ns = (n,) if n is not None else self.n_values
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


def compose(
    base: training.Preset,
    name: str,
    description: str,
    criteria: Criteria,
    *,
    env: dict | None = None,
    ppo: dict | None = None,
    hp: dict | None = None,
    **axes,
) -> ConvergencePreset:
    """The training preset ``base`` as an experiment: its env, learner and hyperparameters with the
    field changes ``env``, ``ppo`` and ``hp`` (dicts), under ``criteria`` and with ``axes`` (the other
    `ConvergencePreset` fields); the budget is the learner's ``num_updates``."""
    learner = dataclasses.replace(base.ppo, **(ppo or {}))
    return ConvergencePreset(
        name,
        description,
        dataclasses.replace(base.env, **(env or {})),
        learner,
        base.hp.replace(**(hp or {})),
        criteria,
        budget_updates=learner.num_updates,
        **axes,
    )


# The CI-sized learner: 8 envs x 8 steps an update, 2 minibatches x 2 epochs, 4 updates.
_TINY = dict(num_envs=8, unroll_length=8, num_minibatches=2, num_epochs=2, num_updates=4, demo_slot=16)
# The quick preset with 128 envs, the batch that reached the threshold in ~250 updates: the shaped task's
# learner on a CPU and on a GPU.
_SHAPED = dict(num_envs=128, num_updates=400)
_SHAPED_CRITERIA = Criteria(eval_every=10, eval_episodes=32, patience=2)


def _cpu_quick() -> ConvergencePreset:
    # Exercises the whole pipeline in about two minutes on a 2-core CPU (run in CI); converges nothing.
    return compose(
        training.preset("quick"),
        "shaped-cpu-quick",
        "the whole pipeline in minutes on a 2-core CPU (2 seeds x {M1, 2 demos x 2 strategies} x N 2; "
        "no convergence)",
        Criteria(eval_every=2, eval_episodes=2, patience=1),
        env=dict(max_steps=40),
        ppo=_TINY,
        hp=dict(demo_updates=2),
        seeds=2,
        demos=(0, 1),
        n_values=(2,),
        max_agents=4,
        brax_budget_updates=4,
        strategies=("paper", "recompute+dapg"),
    )


def _cpu() -> ConvergencePreset:
    # The same-CPU comparison: winjax's C-MuJoCo path against brax and PyBullet + SB3, 10 minutes each.
    return compose(
        training.preset("quick"),
        "shaped-cpu-peers",
        "one M1 agent on a 2-core CPU against brax and PyBullet + SB3, 10 minutes each",
        _SHAPED_CRITERIA,
        ppo=_SHAPED,
        seeds=1,
        demos=(),
        n_values=(),
        budget_minutes=10.0,
        max_agents=1,
        solo=False,
        pybullet_budget_s=600.0,
    )


def _gpu_preset(
    name: str, description: str, base: training.Preset | None = None, criteria=_SHAPED_CRITERIA, **changes
) -> ConvergencePreset:
    """The GPU presets' shared set-up: ``base`` (the quick preset) on MJX Warp with the shaped learner
    (``_SHAPED``: 128 envs per agent, 400 updates), 10 seeds x ten demos, N = 20."""
    fields = dict(
        env=dict(backend="mjx", mjx_impl="warp"),
        ppo=_SHAPED,
        seeds=10,
        demos=tuple(range(10)),
        n_values=(20,),
        max_agents=110,
        paper_seed0=True,
        # A lone agent's 128 envs leave the GPU idle and each update costs a GPU's latency, not its
        # throughput: the solo agent steps 8x the envs per update, over half the unroll.
        solo_ppo=dataclasses.replace(
            training.preset("quick").ppo, num_envs=1024, unroll_length=16, num_updates=400
        ),
    )
    fields.update(changes)
    return compose(base or training.preset("quick"), name, description, criteria, **fields)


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
        hp=dict(reset_step=320, reset_window=320),
    )


def _quick_on_the_papers_task() -> training.Preset:
    """The quick preset's learner on the paper's own task (`EnvConfig.paper`: 21-number state, sparse
    rewards, 3000-step episodes) with the paper's discount, gamma 0.99."""
    quick = training.preset("quick")
    return dataclasses.replace(quick, env=EnvConfig.paper(), hp=quick.hp.replace(gamma=0.99))


def _paper_task_preset(
    name: str, description: str, base: training.Preset | None = None, **changes
) -> ConvergencePreset:
    """The paper's own task on the GPU presets' set-up: ``base`` (`_quick_on_the_papers_task`) with
    128 envs x 32 steps per agent for 500 updates.

    Evals are as long as an episode (3000 steps), so they come every 20 updates on 16 start states."""
    fields = dict(
        ppo=dict(_SHAPED, num_updates=500),
        criteria=Criteria(eval_every=20, eval_episodes=16, patience=2),
        max_agents=210,
        solo=False,
        brax=False,
    )
    fields.update(changes)
    return _gpu_preset(name, description, base or _quick_on_the_papers_task(), **fields)


def _paper_task() -> ConvergencePreset:
    return _paper_task_preset(
        "paper-task",
        "the paper's protocol on the paper's task: M1 and ten M2 agents (one demonstration each, "
        "N = 20), 10 seeds each; seed 0 alone is the paper's one-agent-per-setting run",
    )


# A demo is 5,800-7,900 steps: 320 steps a move covers it in about 20 moves. The task's own episodes
# last 3000 steps and a curriculum episode a few hundred, so most auto-resets go to the frontier
# (reset_fraction 0.9) for a fair share of the envs to be there at any time.
_CURRICULUM = dict(
    reset_fraction=0.9,
    reset_threshold=0.5,
    reset_min_episodes=16,
    reset_step=320,
    reset_window=320,
    reset_horizon=200,
    reset_forward=50,
)


# A person's demonstration takes 6,000-8,000 steps for what the arm can do in about 100: the paced
# curriculum gives a demo-started episode 300 steps plus a tenth of the demo's remaining steps, so an
# episode that fails ends soon, and moves the frontier half as far each time. On a CPU run of demo 0
# both stalled where the demo holds the window about 20 cm from its opening for thousands of steps:
# ``paced-dapg`` keeps DAPG's demo term at its first weight throughout the curriculum, ``paced-loose``
# moves the frontier at a success rate of 0.3, and ``paced-motion`` measures its moves along the demo's
# motion, so that a stretch where the person holds still costs none. ``paced-all`` starts every episode
# of the reverse phase at the frontier: at 0.9, the task's own 3000-step episodes hold about 40 % of the
# envs at any time.
_PACED = (("reset_pace", 0.1), ("reset_horizon", 300), ("reset_step", 160))
_RETIMED = (
    ("reset_step", 8),
    ("reset_window", 16),
    ("reset_horizon", 200),
    ("reset_pace", 1.0),
    ("reset_fraction", 1.0),
    ("policy_lr", 3e-4),
    ("reset_memory", 20),
)
_RETIMED_TARGET = (*_RETIMED, ("reset_target_range", 1.0))
# Demo starts over the whole demonstration behind the frontier, which is judged by those near it.
_SPREAD = (("reset_window", 10000), ("reset_judge_window", 16))
_GATED = (("reset_forward_threshold", 0.5), ("reset_task_horizon", 500))
_WIDEN = (("reset_widen", 1), ("reset_forward", 100), ("reset_forward_threshold", 0.5))
_VARIANTS = (
    ("paced", _PACED),
    ("paced-dapg", (*_PACED, ("dapg_lambda1", 1.0))),
    ("paced-loose", (*_PACED, ("reset_threshold", 0.3))),
    ("paced-motion", (*_PACED, ("reset_by_motion", 1))),
    ("paced-all", (*_PACED, ("reset_fraction", 1.0))),
    ("paced-all-motion", (*_PACED, ("reset_fraction", 1.0), ("reset_by_motion", 1))),
    ("paced-all-slow", (*_PACED, ("reset_fraction", 1.0), ("policy_lr", 3e-4))),
    ("paced-all-ent", (*_PACED, ("reset_fraction", 1.0), ("ent_coef", 0.005))),
    # The slow step where the frontier stalled before the pickup (86 % back on a CPU run of 500
    # updates, success from it falling from 0.4 to 0.1): an entropy bonus against the shrinking policy,
    # or starts spread over the whole demo behind the frontier against forgetting what comes after it.
    ("paced-all-slow-ent", (*_PACED, ("reset_fraction", 1.0), ("policy_lr", 3e-4), ("ent_coef", 0.005))),
    # gamma 0.997: a discount horizon of about 330 control steps (5.5 s at 60 Hz) instead of 100. The
    # paper's 0.99 suits an episode the paper's agent finishes within 90 steps; winjax's arm takes a few
    # hundred control steps from before the lift to the opening, where 0.99 leaves 0.99^300 = 5 % of
    # the installation's reward. On a CPU run of demo 0 the frontier passed the lift, where it stalled
    # at 0.99, by update 60.
    ("paced-all-slow-g997", (*_PACED, ("reset_fraction", 1.0), ("policy_lr", 3e-4), ("gamma", 0.997))),
    # Three tenths of the demo's remaining steps instead of one. With demo rows the agent approaches the
    # window at about the person's pace: from 89 % back on demo 0, 850 of the 881 steps that 0.1 gives
    # go to the approach, while the carry after the pickup took about 800 from the later frontiers.
    ("paced-all-slow-long", (*_PACED, ("reset_fraction", 1.0), ("policy_lr", 3e-4), ("reset_pace", 0.3))),
    # Judged by the episodes of about the last 20 updates, not by all since the frontier last moved: on
    # a CPU run of ``paced-all-slow-long`` with the hold grasp the frontier stood 72 % back from update
    # 60 to 500, its success rising to about 0.5 an update while the rate since it stopped was 0.2.
    (
        "paced-all-slow-long-recent",
        (*_PACED, ("reset_fraction", 1.0), ("policy_lr", 3e-4), ("reset_pace", 0.3), ("reset_memory", 20)),
    ),
    # A quarter of the curriculum's starts at the agent's own recent pickups, so that the carry is
    # trained from the grips the agent makes: with demo rows it approaches as the person did and then
    # fails the carry from its own grasp, which it is never started at otherwise.
    (
        "paced-all-slow-long-own",
        (
            *_PACED,
            ("reset_fraction", 1.0),
            ("policy_lr", 3e-4),
            ("reset_pace", 0.3),
            ("reset_memory", 20),
            ("reset_own", 0.25),
        ),
    ),
    # For demonstrations retimed to the arm's speed (``demo_retime``: 200-330 steps instead of
    # 6,000-8,000): the frontier moves 8 steps at a time, demo starts spread over the 16 behind it,
    # and an episode gets 200 steps plus all of the demo's remaining ones.
    ("retimed", _RETIMED),
    # The frontier moves at a success rate of 0.8, not 0.5: at 0.5 it reached the retimed demo's
    # start by update 51 and 221 on a CPU run of demo 0, with episodes from there succeeding about
    # half the time, and no eval from the task's own starts installed.
    ("retimed-strict", (*_RETIMED, ("reset_threshold", 0.8))),
    # The forward phase over 200 updates instead of 50: on a CPU run of ``retimed`` the policy that
    # had reached the retimed demo's start collided from it in every episode 50 updates after the
    # starts had widened to the task's own.
    ("retimed-slow-forward", (*_RETIMED, ("reset_forward", 200))),
    # Demo starts with the target's pose drawn as the task draws it, around the demonstration's: a
    # policy trained from one demonstration's states never saw the target move, and from starts a
    # centimetre or two off it did not even pick the window up.
    ("retimed-target", _RETIMED_TARGET),
    # On an H200 run of ``retimed-target`` the frontier of most demonstrations stood 90-99 % back from
    # update 80 on, success from it about 0.05: its episodes timed out (70-90 %) though 50-80 % had
    # picked the window up. Two answers, one each: a quarter of the curriculum's starts at the
    # agent's own pickups (the carry from the agent's own grips), and 500 steps on top of the demo's
    # remaining ones instead of 200 (the timeouts).
    ("retimed-target-own", (*_RETIMED_TARGET, ("reset_own", 0.25))),
    ("retimed-target-long", (*_RETIMED_TARGET, ("reset_horizon", 500))),
    # The window panel's pose drawn too, at the demo starts before the pickup: from a demonstration's
    # start a ``retimed`` policy picked the window up 23 times in 32 with the panel moved as the task
    # moves it, and 32 in 32 with it where the demonstration had it.
    ("retimed-target-panel", (*_RETIMED_TARGET, ("reset_panel_range", 1.0))),
    # Demo starts spread over the whole demonstration behind the frontier, the frontier judged by those
    # within 16 steps of it: on a CPU run of the variants above (demonstration 0) success from the
    # frontier fell from about 0.35 to 0 while it stood still, as if what comes after it, no longer
    # started at, was forgotten.
    ("retimed-target-wide", (*_RETIMED_TARGET, *_SPREAD)),
    # With the spread starts half of the stalled frontier's episodes still timed out (CPU, demonstration
    # 0): 500 steps on top of the demonstration's own instead of 200.
    ("retimed-target-wide-long", (*_RETIMED_TARGET, *_SPREAD, ("reset_horizon", 500))),
    # The forward phase widens only while the task's own starts succeed at 0.5 or more, their
    # training episodes cut (and bootstrapped) at 500 steps meanwhile, as long as a demo start's at
    # the demo's first state: on an H200 run of the variants above, agents whose frontier had reached
    # the demo's start, succeeding from it about half the time, lost that within the 50 updates of a
    # fixed forward phase, and their evals from the task's own starts stayed near 0.
    ("retimed-target-gated", (*_RETIMED_TARGET, *_GATED)),
    ("retimed-target-wide-gated", (*_RETIMED_TARGET, *_SPREAD, *_GATED)),
    # The gate with the window panel's pose drawn at the demo starts before the pickup: on an H200 run of
    # the gated arm over ten demonstrations, two whose frontier had reached the demonstration's start
    # held the mix of starts with no success from the task's own, where the panel lies elsewhere.
    ("retimed-target-panel-gated", (*_RETIMED_TARGET, ("reset_panel_range", 1.0), *_GATED)),
    # The gate with half the demo starts anywhere behind the frontier: on CPU runs of the gated arm,
    # once the frontier reached the demonstration's start the policy no longer installed from 10 steps
    # after the demonstration's own pickup, as if the carry, no longer started at, was forgotten; the
    # spread starts of ``-wide-gated`` keep it but judge the frontier by as few as a sixteenth of its starts.
    ("retimed-target-replay-gated", (*_RETIMED_TARGET, ("reset_replay", 0.5), *_GATED)),
    # The forward phase widens the demo starts themselves: from the demonstration's first states
    # towards fresh draws of the task's own start (joints, window and target), over 100 updates while
    # the episodes from them succeed at 0.5 or more. On an H200 run of the gated arm over ten
    # demonstrations, two frontiers reached the demonstration's start and the gate then held the mix
    # of starts with no success from the task's own: the step from one start to the whole of the
    # task's was too large to learn from.
    (
        "retimed-target-widen",
        (*_RETIMED_TARGET, *_WIDEN),
    ),
    # gamma 0.997 instead of the paper's 0.99: the arm takes 200-330 control steps from a
    # demonstration's start to the opening, where 0.99 leaves 5-13 % of the installation's reward and
    # the pickup's +1 comes about 100 steps in. On an H200 run of ``retimed-target-widen`` the
    # frontier's episodes picked the window up and then timed out (64-95 % on seven demonstrations).
    ("retimed-target-widen-g997", (*_RETIMED_TARGET, *_WIDEN, ("gamma", 0.997))),
    # Half the demo starts anywhere behind the frontier, not judged, while the starts widen: on the
    # H200 run of ``retimed-target-widen``, on demonstrations 2 and 8 success from the demonstration's
    # start fell to about 0 once the frontier stood there and no later state was started at.
    ("retimed-target-widen-replay", (*_RETIMED_TARGET, ("reset_replay", 0.5), *_WIDEN)),
    # Judged, as the others are, by the starts within 320 demo steps of the frontier.
    (
        "paced-all-slow-wide",
        (
            *_PACED,
            ("reset_fraction", 1.0),
            ("policy_lr", 3e-4),
            ("reset_window", 10000),
            ("reset_judge_window", 320),
        ),
    ),
)


def _paper_task_strategies() -> ConvergencePreset:
    return _paper_task_preset(
        "paper-task-strategies",
        "the paper's task: M1, the paper's strategy (N = 20) and the adaptive reverse-then-forward "
        "curriculum from demo states with the demo rows in every batch (recompute+dapg+reset, N = 500), "
        "as it is and paced to the task's time with every reverse-phase episode at the frontier and the "
        "slower policy step, 10 seeds x ten demonstrations, in one program",
        # Without demo rows in the batch the frontier stalled 5 % back from installation on a CPU
        # run of demo 0 (success from it about 0.2 for 200 updates); with them it walked back 44 %.
        # ``@paced-all-slow`` walked it back 81-94 % of every demonstration in 280 updates on an H200.
        strategies=("paper", "recompute+dapg+reset", "recompute+dapg+reset@paced-all-slow"),
        strategy_n=(("recompute+dapg+reset", 500),),
        hp=_CURRICULUM,
        variants=_VARIANTS,
        max_agents=310,
        budget_minutes=5.0,
    )


def _paper_task_fidelity() -> ConvergencePreset:
    return _paper_task_preset(
        "paper-task-fidelity",
        "the paper's batch shape on the paper's task (one env x 4000 steps an epoch, Spinning Up's PPO): "
        "M1 and M2 with each of the ten demonstrations (N = 20), 5 seeds each, reward against epoch",
        # The ``paper`` training preset's learner: the paper's batch shape and Spinning Up's settings.
        dataclasses.replace(training.preset("paper"), env=EnvConfig.paper()),
        ppo=dict(num_updates=150),
        criteria=Criteria(eval_every=10, eval_episodes=8, patience=2),
        seeds=5,
        # Each of an epoch's 4,000 control steps waits for the one before: an H200 steps the 55 agents
        # at 25 K env steps/s, 40 epochs in 5 minutes, so the 150 epochs take about 25.
        budget_minutes=27.0,
        max_agents=55,
    )


def _paper_task_cpu() -> ConvergencePreset:
    # Every code path of the paper-task presets in about a minute on a 2-core CPU (run in CI):
    # the paper's observation and rewards, the paper's strategy and the curriculum with its horizon.
    # Episodes are cut to 60 steps so that some end; it converges nothing.
    return _paper_task_preset(
        "paper-task-cpu",
        "the paper-task pipeline on a 2-core CPU: 2 seeds x {M1, 2 demos x (paper N2, curriculum N4)}",
        env=dict(backend="c", max_steps=60),
        ppo=dict(_TINY, num_envs=4),
        hp=dict(reset_fraction=0.9, reset_min_episodes=1, reset_step=320, reset_horizon=20),
        criteria=Criteria(eval_every=2, eval_episodes=2, patience=1),
        seeds=2,
        demos=(0, 1),
        n_values=(2,),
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
    return _paper_task_preset(
        "paper-task-curriculum-cpu",
        "the paper's task on a 2-core CPU: M1, the paper's strategy, the curriculum, and the "
        "curriculum with demo rows as it is and paced, demonstration 0, 2 seeds, 200 updates",
        env=dict(backend="c"),
        ppo=dict(_SHAPED, num_envs=64, num_updates=200),
        hp=_CURRICULUM,
        criteria=Criteria(eval_every=50, eval_episodes=8, patience=2),
        seeds=2,
        demos=(0,),
        paper_seed0=False,
        strategies=("paper", "reset", "recompute+dapg+reset", "recompute+dapg+reset@paced"),
        strategy_n=(("reset", 200), ("recompute+dapg+reset", 200)),
        variants=_VARIANTS,
        max_agents=10,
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


def as_ran(name: str, agents: Sequence[dict]) -> ConvergencePreset:
    """The preset a result file names (under its current name or an earlier one) with the demo
    strategies its M2 runs ``agents`` ran, in the order they ran (``paper`` if none)."""
    ran: list[str] = []
    for row in agents:
        if row["demo"] is not None and row["strategy"] not in ran:
            ran.append(row["strategy"])
    return dataclasses.replace(preset(RECORDED_NAMES.get(name, name)), strategies=tuple(ran) or ("paper",))
