"""The training driver: jitted chunks of K updates, with evaluation, records, checkpoints and stopping.

`make_train` is a whole run in one program; the driver cuts the same run into chunks so that between
them it can evaluate the deterministic policy on fixed start states, show progress, write metrics,
save a checkpoint and stop at a success threshold or a budget. A chunk is
``jit(vmap(scan(update, K)))`` over ``S`` seeds, its carry donated (updated in place, never copied), and
placed on a `Mesh` over envs or seeds (`winjax.ppo.sharding`). Everything a chunk reads is in the
checkpoint, and the eval keys are fixed at the start, so an interrupted and resumed run computes exactly
what an uninterrupted one does.

Under ``jax.distributed.initialize`` every process calls `train` with the same arguments; the mesh
spans all processes' devices, inputs are placed shard by shard (`winjax.ppo.sharding.put_global`),
metrics are read back replicated, every process takes part in the orbax checkpoint (each writing its
own shards), the processes agree on when to stop (process 0's decision is broadcast), and only
process 0 writes the records, shows progress and prints.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import sys
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from winjax import interrupts
from winjax.checks import COUNT, check
from winjax.env.config import EnvConfig, check_warp_sized
from winjax.ppo import checkpoint as ckpt
from winjax.ppo import records
from winjax.ppo.callbacks import (
    Callback,
    ChunkInfo,
    ProgressBar,
    RecordFiles,
    Start,
    StopOnInterrupt,
    as_callbacks,
    nonfinite_warnings,
)
from winjax.ppo.config import PPOConfig
from winjax.ppo.demo import DemoSet
from winjax.ppo.evaluation import EvalMetrics, evaluate_seeds
from winjax.ppo.hparams import HParams, check_hparams, stack_hparams
from winjax.ppo.run_config import RunConfig
from winjax.ppo.sharding import (
    ENV_AXIS,
    SEED_AXIS,
    carry_shardings,
    check_divisible,
    check_processes,
    is_primary,
    make_mesh,
    put_global,
    replicated,
    to_host,
)
from winjax.ppo.train import PPO, Carry, LearnerState, make_ppo

__all__ = [
    "Callback",
    "ChunkInfo",
    "LoopState",
    "ProgramCache",
    "RunConfig",
    "RunResult",
    "nonfinite_warnings",
    "seed_hparams",
    "train",
]


@dataclasses.dataclass(frozen=True)
class LoopState:
    """The loop's counters, saved in every checkpoint (as ``meta["driver"]``) and restored on resume.

    Attributes:
        updates: updates done.
        chunks: chunks done.
        streak: consecutive evals that met the stopping threshold.
        elapsed_s: seconds of training and eval, summed over resumed runs.
        stop_reason: why the loop stopped (None while it runs).
    """

    updates: int = 0
    chunks: int = 0
    streak: int = 0
    elapsed_s: float = 0.0
    stop_reason: str | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class RunResult:
    """The outcome of `train`.

    Attributes:
        ppo: the run's `PPO` (env, config, networks, demos).
        carry: final `Carry` with a leading seed axis ``[S, ...]``.
        hparams: `HParams` ``[S]``.
        history: ``{"updates": rows, "evals": rows, "timing": rows}`` (see `winjax.ppo.records`).
        stop_reason: ``"threshold"``, ``"budget"`` or ``"interrupted"``.
        updates: updates done.
        env_steps: env steps per seed.
        out_dir: where files and checkpoints went (None: nowhere).
        compile_s: seconds spent compiling the chunk and eval programs in this process.
        wall_s: seconds of this process's training loop (compiles excluded).
        eval_keys: key[E]: the eval start states' keys (``env.reset(eval_keys[e])``), fixed for the run;
            pass them to `winjax.ppo.evaluation.evaluate_seeds` to score a policy on the same starts.
    """

    ppo: PPO
    carry: Carry
    hparams: HParams
    history: dict
    stop_reason: str
    updates: int
    env_steps: int
    out_dir: str | None
    compile_s: float
    wall_s: float
    eval_keys: jax.Array | None = None

    @property
    def seeds(self) -> int:
        return int(np.shape(self.hparams.policy_lr)[0])

    @property
    def evals(self) -> list[dict]:
        return self.history["evals"]

    def final_eval(self) -> list[dict]:
        """The last eval's rows (one per seed)."""
        if not self.evals:
            return []
        last = self.evals[-1]["update"]
        return [r for r in self.evals if r["update"] == last]

    def learner(self, seed: int = 0) -> LearnerState:
        return jax.tree.map(lambda x: x[seed], self.carry.learner)

    def policy(self, seed: int = 0) -> Callable[..., jax.Array]:
        """``policy(obs, key=None) -> action``: deterministic without a key."""
        learner, ppo = self.learner(seed), self.ppo
        return jax.jit(lambda obs, key=None: ppo.act(learner, obs, key))


@dataclasses.dataclass(eq=False)
class ProgramCache:
    """Compiled programs shared by `train` calls that differ only in hyperparameters, keys and budget.

    A benchmark that trains groups of agents one after another passes the same cache to each call: the
    second call reuses the first one's `PPO` and compiled chunk and eval programs instead of compiling
    them again (JAX's persistent cache cannot serve programs with host callbacks, such as the C
    backend's). It is only used when the env, config, demos, seed count, devices and eval settings are
    the same objects and values; otherwise it is rebuilt.
    """

    signature: tuple | None = None
    ppo: PPO | None = None
    chunks: dict = dataclasses.field(default_factory=dict)
    eval_program: Callable | None = None


def seed_hparams(hparams: HParams, seeds: int) -> HParams:
    """``[S]``-stacked hyperparameters: scalars repeated, already-stacked ones checked."""
    shape = np.shape(hparams.policy_lr)
    if shape == ():
        return stack_hparams([hparams] * seeds)
    if seeds not in (1, shape[0]):
        raise ValueError(f"hparams are stacked for {shape[0]} settings but seeds = {seeds}")
    return hparams


def _strip_weak(tree):
    """Fixes dtypes (no weak types), so a restored carry hits the same compiled program as a fresh one."""
    return jax.tree.map(
        lambda x: x if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else jnp.asarray(x, x.dtype), tree
    )


def _eval_steps_default(env) -> int:
    cfg = getattr(env, "config", None)
    return int(getattr(cfg, "max_steps", 100))


def train(
    env,
    config: PPOConfig,
    hparams: HParams,
    run: RunConfig | None = None,
    demos: DemoSet | None = None,
    callbacks: Sequence[Callback | Callable[[ChunkInfo], None]] = (),
    *,
    out_dir: str | None = None,
    resume: bool = False,
    progress: bool = True,
    devices: Sequence[jax.Device] | None = None,
    split: str = "env",
    max_to_keep: int = 2,
    tensorboard: bool = True,
    programs: ProgramCache | None = None,
) -> RunResult:
    """Trains ``run.seeds`` seeds of PPO in chunks of ``run.eval_every`` updates, evaluating between chunks.

    Args:
        env: satisfies `winjax.types.Env` (single-env functions).
        config: static PPO configuration.
        hparams: `HParams`, scalar (shared by all seeds) or stacked ``[S]``.
        run: evaluation, stopping and budget (`RunConfig`; default ``RunConfig()``). Seed ``s`` trains
            from ``split(key_init, S)[s]`` of ``jax.random.key(run.seed)``.
        demos: optional `DemoSet` for mode M2.
        callbacks: `winjax.ppo.callbacks.Callback` objects, or functions of each chunk's `ChunkInfo`,
            called after the driver's own (progress bar, record files).
        out_dir: directory for CSV/JSON/TensorBoard records, the plot and the checkpoints (None: none).
        resume: continue from ``out_dir``'s latest checkpoint (a fresh start if it has none).
        progress: show a tqdm bar.
        devices: devices for the mesh (default: all, of every process).
        split: what the mesh splits: ``"env"`` (each seed's envs, gradients all-reduced) or ``"seed"``
            (whole seeds per device, no communication inside a chunk; ``seeds`` must divide).
        max_to_keep: checkpoints kept.
        tensorboard: write TensorBoard events when ``tensorboardX`` is importable.
        programs: a `ProgramCache` to reuse compiled programs across calls (see there).

    Returns:
        A `RunResult`.

    Raises:
        ValueError: ``out_dir`` already holds a checkpoint and ``resume`` is False, the checkpoint was
            written with other settings, the envs (seeds) do not split over the devices, or in a
            multi-process run the devices do not span every process.
    """
    run = RunConfig() if run is None else run
    if not isinstance(run, RunConfig):
        raise TypeError(f"train: run must be a RunConfig, got {type(run).__name__}")
    check("train: max_to_keep", max_to_keep, COUNT)
    if split not in ("env", "seed"):
        raise ValueError(f"train: split must be 'env' or 'seed', got {split!r}")
    check_hparams(hparams)
    eval_every, eval_episodes = run.eval_every, run.eval_episodes
    eval_steps = _eval_steps_default(env) if run.eval_steps is None else int(run.eval_steps)
    max_updates = run.max_updates(config.num_updates, config.env_steps_per_update)
    budget_s = run.budget_seconds
    hp = seed_hparams(hparams, run.seeds)
    n_seeds = int(np.shape(hp.policy_lr)[0])
    if isinstance(getattr(env, "config", None), EnvConfig):
        check_warp_sized(env.config, run.worlds(config.num_envs, n_seeds))
    if demos is not None:
        _check_demo_index(hp, demos)

    store = None
    history = {"updates": [], "evals": [], "timing": []}
    state = LoopState()
    compile_s = loop_s = 0.0
    meta_static: dict = {}

    def record() -> dict:
        """The run's record: configs, loop state and history (the checkpoint's meta and metrics.json)."""
        return dict(meta_static, driver=dataclasses.asdict(state), history=history)

    # The Ctrl-C stop comes first: from here on a Ctrl-C stops the run at the next safe point (a setup
    # is finished and nothing is compiled after it, a chunk is finished and saved).
    hooks = [StopOnInterrupt()]
    hooks[0].setup()
    try:
        interrupts.point("setup")
        signature = (
            id(env),
            config,
            id(demos),
            n_seeds,
            tuple(devices or ()),
            split,
            eval_episodes,
            eval_steps,
        )
        if programs is not None and programs.signature == signature:
            ppo = programs.ppo
        else:
            ppo = make_ppo(env, config, demos)
            if programs is not None:
                programs.signature, programs.ppo = signature, ppo
                programs.chunks.clear()
                programs.eval_program = None
        mesh = make_mesh(devices, SEED_AXIS if split == "seed" else ENV_AXIS)
        check_divisible(config.num_envs, mesh, n_seeds)
        check_processes(mesh)
        multi = jax.process_count() > 1
        primary = is_primary()
        rep = replicated(mesh)

        key_init, key_eval = jax.random.split(jax.random.key(run.seed))
        seed_keys = jax.random.split(key_init, n_seeds)
        init_fn = jax.vmap(ppo.init)
        abstract = jax.eval_shape(init_fn, seed_keys, hp)
        shardings = carry_shardings(abstract, mesh)
        # Host values every process computes alike, placed shard by shard (no whole-array transfer).
        hp = put_global(hp, rep)

        run_settings = {"eval_every": eval_every, "eval_episodes": eval_episodes, "eval_steps": eval_steps}
        meta_static = {
            "format": ckpt.FORMAT_VERSION,
            "ppo": ckpt.ppo_config_to_json(config),
            "hparams": ckpt.hparams_to_json(hp),
            "env": ckpt.env_to_json(env),
            "sizes": {"obs": int(env.observation_size), "act": int(env.action_size)},
            "seeds": n_seeds,
            "demos": None if demos is None else list(demos.mask.shape),
            "run": run_settings,
        }
        # Through JSON once, so that it compares equal to what a checkpoint gives back (tuples become lists).
        meta_static = json.loads(json.dumps(meta_static))

        if out_dir is not None:
            out_dir = os.path.abspath(out_dir)
            store = ckpt.CheckpointStore(
                os.path.join(out_dir, ckpt.CHECKPOINT_SUBDIR), max_to_keep=max_to_keep
            )

        latest = None if store is None else store.latest_step()
        if latest is not None and not resume:
            raise ValueError(
                f"{out_dir} already holds a checkpoint (update {latest}): pass --resume (resume=True) to "
                "continue it, or choose another --out"
            )
        if latest is not None:
            abstract_eval = jax.eval_shape(lambda k: jax.random.split(k, eval_episodes), key_eval)
            saved = store.restore_meta(latest)
            _check_same_run(saved, meta_static, out_dir)
            restored = store.restore(abstract, abstract_eval, shardings, latest)
            carry, eval_keys = restored.carry, restored.eval_keys
            history = restored.meta["history"]
            state = LoopState(**restored.meta["driver"])
        else:
            if resume and out_dir is not None and primary:
                print(f"winjax: no checkpoint in {out_dir} yet: starting a fresh run", file=sys.stderr)
            carry = jax.jit(lambda k, h: _strip_weak(init_fn(k, h)), out_shardings=shardings)(
                put_global(seed_keys, rep), hp
            )
            eval_keys = put_global(jax.random.split(key_eval, eval_episodes), rep)

        def chunk(carry: Carry, hp: HParams, length: int):
            def one_seed(c: Carry, h: HParams):
                demo_rows = ppo.prepare_demos(h)
                return jax.lax.scan(lambda cc, _: ppo.update(cc, h, demo_rows), c, None, length=length)

            new_carry, metrics = jax.vmap(one_seed)(carry, hp)
            return _strip_weak(new_carry), metrics

        @functools.cache
        def chunk_program(length: int):
            nonlocal compile_s
            if programs is not None and length in programs.chunks:
                return programs.chunks[length]
            t0 = time.perf_counter()
            fn = jax.jit(
                functools.partial(chunk, length=length),
                in_shardings=(shardings, rep),
                out_shardings=(shardings, rep),
                donate_argnums=0,
            )
            compiled = fn.lower(abstract_with(shardings), hp).compile()
            compile_s += time.perf_counter() - t0
            if programs is not None:
                programs.chunks[length] = compiled
            return compiled

        def abstract_with(sh):
            return jax.tree.map(lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s), abstract, sh)

        @functools.cache
        def eval_program():
            """Compiled ahead, on first use, so that its compile stays out of the first eval's clock."""
            nonlocal compile_s
            if programs is not None and programs.eval_program is not None:
                return programs.eval_program
            t0 = time.perf_counter()
            compiled = (
                jax.jit(
                    lambda learner, keys: evaluate_seeds(ppo, learner, keys, eval_steps),
                    out_shardings=rep,  # every process reads the whole result
                )
                .lower(carry.learner, eval_keys)
                .compile()
            )
            compile_s += time.perf_counter() - t0
            if programs is not None:
                programs.eval_program = compiled
            return compiled

        # The eval start states' keys, so `winjax eval` can score a checkpoint on the run's own starts.
        eval_key_data = (
            None if store is None else np.asarray(to_host(jax.random.key_data(eval_keys))).tolist()
        )
        if primary:  # only process 0 shows progress and writes records
            hooks.append(ProgressBar(progress))
            if out_dir is not None:
                hooks.append(RecordFiles(out_dir, tensorboard=tensorboard))
        hooks += as_callbacks(callbacks)
        for cb in hooks[1:]:
            cb.start(Start(max_updates, state.updates, history, out_dir))
        per_update = config.env_steps_per_update
        saved_at = latest

        def save():
            """Saves the carry unless this update is saved already (or none was trained)."""
            nonlocal saved_at
            if store is not None and saved_at != state.updates and state.updates > 0:
                interrupts.point("checkpoint")
                store.save(state.updates, carry, eval_keys, dict(record(), eval_keys=eval_key_data))
                saved_at = state.updates
                for cb in hooks:
                    cb.saved(record())

        def polled() -> str | None:
            return next((r for r in (cb.stop_reason() for cb in hooks) if r is not None), None)

        while True:
            reason = None
            if state.streak >= run.patience:
                reason = "threshold"
            elif state.updates >= max_updates:
                reason = "budget"
            elif budget_s is not None and state.elapsed_s >= budget_s:
                reason = "budget"
            else:
                reason = polled()
            if reason is None:
                length = min(eval_every, max_updates - state.updates)
                interrupts.point("compile")
                program = chunk_program(length)
                evaluate_now = eval_program()
                reason = polled()  # during the compiles: stop before training
            if multi:  # the clocks and Ctrl-Cs of processes differ: all follow process 0
                reason = _agree(reason)
            if reason is not None:
                state = dataclasses.replace(state, stop_reason=reason)
                break

            interrupts.point("train")
            t0 = time.perf_counter()
            carry, metrics = program(carry, hp)
            metrics = records.flat_metrics(to_host(metrics))
            chunk_s = time.perf_counter() - t0
            interrupts.point("eval")
            t1 = time.perf_counter()
            ev: EvalMetrics = to_host(evaluate_now(carry.learner, eval_keys))
            eval_s = time.perf_counter() - t1

            first = state.updates
            done = first + length
            update_ids = list(range(first, done))
            update_rows = records.rows_from_tree(
                metrics,
                {"update": update_ids, "env_steps": [(u + 1) * per_update for u in update_ids]},
                n_seeds,
                axis_updates=True,
            )
            eval_rows = records.rows_from_tree(
                ev, {"update": done, "env_steps": done * per_update}, n_seeds, axis_updates=False
            )
            steps_per_s = n_seeds * length * per_update / chunk_s
            history["updates"].extend(update_rows)
            history["evals"].extend(eval_rows)
            history["timing"].append(
                {"update": done, "chunk_s": chunk_s, "eval_s": eval_s, "env_steps_per_s": steps_per_s}
            )
            state = LoopState(
                updates=done,
                chunks=state.chunks + 1,
                streak=state.streak + 1 if run.met(eval_rows) else 0,
                elapsed_s=state.elapsed_s + chunk_s + eval_s,
            )
            loop_s += chunk_s + eval_s
            info = ChunkInfo(
                done,
                done * per_update,
                eval_rows,
                steps_per_s,
                chunk_s,
                eval_s,
                compile_s,
                first,
                update_rows,
            )
            for cb in hooks:
                cb.chunk(info)
            if store is not None and state.chunks % run.checkpoint_every == 0:
                save()
        save()
    finally:
        for cb in reversed(hooks):
            cb.end(record())
        if store is not None:
            store.close()
    return RunResult(
        ppo=ppo,
        carry=carry,
        hparams=hp,
        history=history,
        stop_reason=state.stop_reason,
        updates=state.updates,
        env_steps=state.updates * per_update,
        out_dir=out_dir,
        compile_s=compile_s,
        wall_s=loop_s,
        eval_keys=eval_keys,
    )


_REASONS = (None, "threshold", "budget", "interrupted")


def _agree(reason: str | None) -> str | None:
    """Process 0's stop decision, in every process (a collective: all processes call it together)."""
    from jax.experimental import multihost_utils

    code = multihost_utils.broadcast_one_to_all(np.int32(_REASONS.index(reason)))
    return _REASONS[int(code)]


def _check_same_run(saved: dict, current: dict, out_dir: str) -> None:
    """A resumed run must compute what the saved one did: same configs, hyperparameters and evals."""
    diffs = []
    for name in ("ppo", "hparams", "env", "sizes", "seeds", "demos", "run"):
        if saved.get(name) != current.get(name):
            if isinstance(current.get(name), dict) and isinstance(saved.get(name), dict):
                keys = sorted(
                    k
                    for k in set(saved[name]) | set(current[name])
                    if saved[name].get(k) != current[name].get(k)
                )
                diffs.append(f"{name}: " + ", ".join(keys))
            else:
                diffs.append(f"{name}: {saved.get(name)} != {current.get(name)}")
    if diffs:
        raise ValueError(
            f"cannot resume {out_dir}: its checkpoint was written with other settings ({'; '.join(diffs)})"
        )


def _check_demo_index(hp: HParams, demos: DemoSet) -> None:
    """Every seed's ``demo_index`` names a demonstration of ``demos`` (JAX would clamp it silently)."""
    n = int(demos.mask.shape[0])
    index = np.asarray(hp.demo_index)
    if np.any(index >= n):
        raise ValueError(
            f"HParams.demo_index must be below the number of demonstrations ({n}), got {index.max().item()}"
        )
