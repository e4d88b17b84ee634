"""PPO's static structure (`PPOConfig`): what changes the shape or the structure of the compiled program.

Every field of `PPOConfig` changes the shape or the structure of the compiled program, so changing it
recompiles and it cannot be vmapped. The sweepable numbers are `winjax.ppo.hparams.HParams`: a stacked
`HParams` can be vmapped together with the PRNG key, so ``jax.jit(jax.vmap(train))(keys, stacked_hparams)``
runs one program for many seeds and settings. The split answers "what can I sweep?" from the types alone.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from winjax.checks import COUNT, POSITIVE, SIZE, Rule, check_fields

PolicyKind = Literal["gaussian", "tanh"]
_ACTIVATIONS = ("tanh", "relu", "elu", "swish")


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static structure of a PPO run (hashable; any change recompiles).

    Attributes:
        num_envs: environments stepped in parallel (vmapped) during the rollout.
        unroll_length: control steps per environment per update; one update's batch has
            ``num_envs * unroll_length`` rows.
        num_minibatches: minibatches per epoch; must divide the batch size.
        num_epochs: passes over the batch per update.
        num_updates: updates in one `make_train` run (the length of its outer ``lax.scan``).
        policy_hidden: hidden layer widths of the policy MLP.
        value_hidden: hidden layer widths of the value MLP.
        activation: hidden activation, one of ``tanh``, ``relu``, ``elu``, ``swish``.
        policy: ``gaussian`` (diagonal Gaussian with state-independent log std, actions clipped to
            [-1, 1] before the env) or ``tanh`` (the Gaussian sample squashed by tanh).
        normalize_obs: normalise observations with running statistics (`winjax.ppo.normalize`).
        normalize_advantage: standardise advantages over each update's whole batch (demo rows included,
            as the paper's buffer does).
        clip_value: clip the value loss around the stored value (``HParams.value_clip_eps``).
        target_kl: if set, stop an update's remaining minibatch steps once the approximate KL of the
            agent rows exceeds ``1.5 * target_kl`` (Spinning Up's rule). ``None`` disables it.
        demo_slot: rows of each update's batch reserved for demonstrations (0: no slot). The slot is the
            tail of the env-major batch; it holds agent rows whenever no demo row is active there.
        demo_strategy: which demonstration strategies run: a name of `winjax.ppo.strategies.STRATEGIES`, several
            joined by ``+`` (``"recompute+dapg"``) or a tuple of names. At most one *slot* strategy
            (``paper``, ``recompute``, or ``switch``: either, per run: how demo rows in the batch get
            log p, advantages and targets; without one the slot keeps agent rows); any of the *added*
            ones (``dapg``, ``sil``: loss terms on the demo rows; ``reset``: episodes started from
            demo states). See `demo_strategies` and `winjax.ppo.strategies`.
        bc_steps: behaviour-cloning warm start: Adam steps on ``-mean log π(a|s)`` over the run's demo
            before the first update (0: none). Runs only when ``hp.demo_updates > 0``.
        critic_steps: critic warm start: Adam steps regressing V(s) on the demo's discounted
            return-to-go before the first update (0: none). Runs only when ``hp.demo_updates > 0``.
        sil_agent_rows: the ``sil`` term also imitates the agent's own rows whose episode ended in a
            success (a termination with positive reward) within the unroll.
        demo_diagnostics: record the per-update diagnostics of demo rows (ratio quantiles, gradient
            share; one extra forward and backward pass over the batch per update).
        adam_eps: Adam's epsilon.
        obs_clip: normalised observations are clipped to ``[-obs_clip, obs_clip]``.
        obs_std_floor: the observation normaliser divides by ``sqrt(var + obs_std_floor^2)``: a feature
            whose running variance is near 0 (the target's pose, while every episode starts from the
            states of one demonstration) is scaled as if it varied by this much, not by ``1e-4``.
    """

    num_envs: int = 64
    unroll_length: int = 16
    num_minibatches: int = 4
    num_epochs: int = 4
    num_updates: int = 100
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    policy: PolicyKind = "gaussian"
    normalize_obs: bool = True
    normalize_advantage: bool = True
    clip_value: bool = False
    target_kl: float | None = None
    demo_slot: int = 0
    demo_strategy: str | tuple[str, ...] = "paper"
    bc_steps: int = 0
    critic_steps: int = 0
    sil_agent_rows: bool = False
    demo_diagnostics: bool = True
    adam_eps: float = 1e-5
    obs_clip: float = 10.0
    obs_std_floor: float = 1e-4

    def __post_init__(self):
        if isinstance(self.demo_strategy, list):
            object.__setattr__(self, "demo_strategy", tuple(self.demo_strategy))
        # Tuples keep the config hashable even when a caller passes lists.
        for name in ("policy_hidden", "value_hidden"):
            if isinstance(getattr(self, name), (list, np.ndarray)):
                object.__setattr__(self, name, tuple(getattr(self, name)))
        check_fields(self, PPO_RULES)
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"PPOConfig.num_minibatches must divide the batch evenly: num_envs * unroll_length = "
                f"{self.batch_size} is not divisible by num_minibatches = {self.num_minibatches}"
            )
        if self.demo_slot > self.batch_size:
            raise ValueError(
                f"PPOConfig.demo_slot must lie in [0, num_envs * unroll_length = {self.batch_size}], "
                f"got {self.demo_slot}"
            )
        if self.policy not in ("gaussian", "tanh"):
            raise ValueError(f"PPOConfig.policy must be 'gaussian' or 'tanh', got {self.policy!r}")
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"PPOConfig.activation must be one of {_ACTIVATIONS}, got {self.activation!r}")

    @property
    def batch_size(self) -> int:
        """Rows in one update's batch: ``num_envs * unroll_length``."""
        return self.num_envs * self.unroll_length

    @property
    def demo_strategies(self) -> tuple[str, ...]:
        """``demo_strategy`` as a tuple of names (``"recompute+dapg"`` -> ``("recompute", "dapg")``)."""
        spec = self.demo_strategy
        names = spec.split("+") if isinstance(spec, str) else list(spec)
        return tuple(n.strip() for n in names if n.strip())

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def env_steps_per_update(self) -> int:
        """Environment steps simulated per update (slot rows included: they are simulated either way).

        Host code computes exact totals as ``int(update_idx) * env_steps_per_update``; a device int32
        counter would wrap at 2**31 steps, which a GPU run reaches in under an hour.
        """
        return self.batch_size

    @classmethod
    def paper(cls, **overrides) -> PPOConfig:
        """The paper's batch shape, which follows Spinning Up's PPO defaults.

        One environment, 4000 steps per update ("epoch"), (64, 64) tanh MLPs, full-batch gradient
        steps repeated 80 times with early stopping at a KL of 0.01, advantages standardised, no
        observation normalisation, and a demo slot of 2000 rows (half the buffer; the paper gives no
        number). Unlike Spinning Up, the KL stop also ends the value steps of that update.
        """
        fields = dict(
            num_envs=1,
            unroll_length=4000,
            num_minibatches=1,
            num_epochs=80,
            policy_hidden=(64, 64),
            value_hidden=(64, 64),
            activation="tanh",
            policy="gaussian",
            normalize_obs=False,
            normalize_advantage=True,
            clip_value=False,
            target_kl=0.01,
            demo_slot=2000,
            demo_strategy="paper",
            adam_eps=1e-8,
        )
        fields.update(overrides)
        return cls(**fields)


# What each numeric field may hold (`winjax.checks`); every numeric field has a rule.
PPO_RULES = {
    "num_envs": COUNT,
    "unroll_length": COUNT,
    "num_minibatches": COUNT,
    "num_epochs": COUNT,
    "num_updates": COUNT,
    "policy_hidden": Rule(integer=True, low=1, shape=(None,)),
    "value_hidden": Rule(integer=True, low=1, shape=(None,)),
    "target_kl": Rule(low=0.0, low_open=True, optional=True),
    "demo_slot": SIZE,
    "bc_steps": SIZE,
    "critic_steps": SIZE,
    "adam_eps": POSITIVE,
    "obs_clip": POSITIVE,
    "obs_std_floor": POSITIVE,
}
