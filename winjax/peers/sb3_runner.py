"""Stable-Baselines3 PPO against a time budget: the loop both SB3 peers of the convergence benchmark run.

The peers differ in their simulator only: PyBullet (`winjax.peers.pybullet`, the paper's stack)
and winjax's own physics through its gymnasium face (`winjax.peers.sb3`). Both train the same
SB3 PPO (`SB3_DEFAULTS`), evaluate the deterministic policy on the same fixed start states, and stop
at the same budget or success criterion, so what separates them is the simulator, and what separates
SB3 on winjax's physics from winjax is the learner.

Needs the ``peers`` extra (stable-baselines3, a CPU torch). Imports neither JAX nor winjax's env.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np

EVAL_SEED_BASE = 1_000_000  # eval episode i starts from reset(seed=EVAL_SEED_BASE + i), whatever the run seed

SB3_DEFAULTS = dict(
    # The batch shape of winjax's quick preset: 2048 rows per update, 4 minibatches (512), 4 epochs.
    n_steps_total=2048,
    batch_size=512,
    n_epochs=4,
    learning_rate=1e-3,
    gamma=0.98,
    gae_lambda=0.95,
    clip_range=0.2,
    ent_coef=0.0,
    vf_coef=0.5,
    max_grad_norm=0.5,
    log_std_init=-0.5,
)


def evaluate(policy_fn, env, episodes: int, seed_base: int = EVAL_SEED_BASE) -> dict:
    """Runs ``policy_fn(obs) -> action`` from the fixed starts ``reset(seed=seed_base + i)``, i < episodes.

    ``env``'s info must hold ``installed``, ``grasped`` and ``collided``; ``task_reward`` (the reward
    without shaping), where it has one, gives ``mean_task_return`` (else None).
    """
    rows, task_returns = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed_base + i)
        ret = task_ret = 0.0
        length, done, info = 0, False, {}
        while not done:
            obs, r, term, trunc, info = env.step(policy_fn(obs))
            ret += r
            task_ret += info.get("task_reward", np.nan)
            length += 1
            done = term or trunc
        rows.append((info["installed"], info["grasped"], info["collided"], ret, length))
        task_returns.append(task_ret)
    a = np.array(rows, float)
    task = float(np.mean(task_returns))
    return dict(
        success_rate=float(a[:, 0].mean()),
        pickup_rate=float(a[:, 1].mean()),
        collision_rate=float(a[:, 2].mean()),
        mean_return=float(a[:, 3].mean()),
        mean_task_return=None if np.isnan(task) else task,
        mean_length=float(a[:, 4].mean()),
    )


def measure_env_rate(env, seconds: float = 10.0, seed: int = 0) -> float:
    """Env (control) steps per second of ``env`` under uniform random actions, resets included."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    steps, t0 = 0, time.perf_counter()
    while True:
        _, _, term, trunc, _ = env.step(rng.uniform(-1.0, 1.0, 7).astype(np.float32))
        steps += 1
        if term or trunc:
            env.reset()
        if steps % 64 == 0 and time.perf_counter() - t0 >= seconds:
            break
    return steps / (time.perf_counter() - t0)


def device_info(note: str | None = None) -> dict:
    n = os.cpu_count()
    return {
        "device": f"{n}-core CPU",
        "processor": platform.processor() or platform.machine(),
        "cpu_count": n,
        "platform": platform.platform(),
        "host": platform.node(),
        "note": note,
    }


def train_sb3(
    make_env: Callable,
    eval_env,
    budget_s: float,
    seed: int = 0,
    eval_every_steps: int = 10_000,
    eval_episodes: int = 16,
    success_threshold: float = 0.9,
    patience: int = 3,
    n_envs: int = 1,
    *,
    benchmark: str,
    env: dict,
    vec_env: str,
    versions: dict,
    env_rate_s: float = 0.0,
    note: str | None = None,
    normalize_obs: bool = True,
    threads: int = 1,
    verbose: bool = True,
    **sb3_overrides,
) -> dict:
    """Trains SB3 PPO on ``make_env()`` envs until ``budget_s`` seconds of training or the threshold.

    The training clock counts rollouts and updates, not evals. An eval (deterministic policy, the same
    ``eval_episodes`` starts of ``eval_env`` every time) runs before training and after every
    ``eval_every_steps`` env steps; the run stops once ``success_rate >= success_threshold`` on
    ``patience`` consecutive evals (``time_to_threshold_s``: the training clock at the last of them)
    or when the clock passes ``budget_s`` (checked every env step; the run is then censored at the
    budget). ``sb3_overrides``: keys of ``SB3_DEFAULTS``.

    ``threads``: torch's intra-op threads. One env feeds the (64, 64) MLPs one row at a time, and on the
    2-core CPU one thread trained 1.3-2.2x faster than two (475 and 680 vs 354 and 309 steps/s, alternating
    in one process while other jobs loaded the machine): two threads only add synchronisation.

    Returns the peer's record (``benchmark``): its settings (``config``, with the peer's ``env`` and
    ``vec_env`` described and the SB3 settings under ``sb3``), the ``versions`` of its stack, the device
    (with ``note``), the env's random-action rate over ``env_rate_s`` seconds first (None for 0), evals,
    stop reason, times and rates.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    unknown = set(sb3_overrides) - set(SB3_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown SB3 settings {sorted(unknown)}; allowed: {sorted(SB3_DEFAULTS)}")
    hp = dict(SB3_DEFAULTS, **sb3_overrides)
    n_steps = hp["n_steps_total"] // n_envs
    if n_steps * n_envs % hp["batch_size"]:
        raise ValueError(f"batch_size {hp['batch_size']} must divide n_steps * n_envs = {n_steps * n_envs}")
    env_rate = None
    if env_rate_s > 0:
        probe = make_env()
        env_rate = measure_env_rate(probe, env_rate_s, seed)
        probe.close()
    torch.set_num_threads(threads)
    load0 = os.getloadavg()

    venv = make_vec_env(make_env, n_envs=n_envs, seed=seed, vec_env_cls=DummyVecEnv)
    venv = VecNormalize(venv, norm_obs=normalize_obs, norm_reward=False, clip_obs=10.0, gamma=hp["gamma"])
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=n_steps,
        batch_size=hp["batch_size"],
        n_epochs=hp["n_epochs"],
        learning_rate=hp["learning_rate"],
        gamma=hp["gamma"],
        gae_lambda=hp["gae_lambda"],
        clip_range=hp["clip_range"],
        ent_coef=hp["ent_coef"],
        vf_coef=hp["vf_coef"],
        max_grad_norm=hp["max_grad_norm"],
        policy_kwargs=dict(
            net_arch=dict(pi=[64, 64], vf=[64, 64]),
            activation_fn=torch.nn.Tanh,
            log_std_init=hp["log_std_init"],
        ),
        device="cpu",
        seed=seed,
        verbose=0,
    )

    def policy_fn(obs):
        o = venv.normalize_obs(obs[None]) if normalize_obs else obs[None]
        return model.predict(o, deterministic=True)[0][0]

    evals: list[dict] = []
    clock = {"train_s": 0.0, "eval_s": 0.0, "streak": 0, "reason": None, "hit": None}

    def run_eval(env_steps: int) -> None:
        t0 = time.perf_counter()
        row = evaluate(policy_fn, eval_env, eval_episodes)
        dt = time.perf_counter() - t0
        clock["eval_s"] += dt
        row = dict(env_steps=int(env_steps), wall_s=round(clock["train_s"], 3), eval_s=round(dt, 3), **row)
        evals.append(row)
        clock["streak"] = clock["streak"] + 1 if row["success_rate"] >= success_threshold else 0
        if clock["streak"] >= patience and clock["hit"] is None:
            clock["hit"] = row
        if verbose:
            task = row["mean_task_return"]
            print(
                f"  {env_steps:>9,d} steps {row['wall_s']:7.1f} s  success {row['success_rate']:.2f}  "
                f"pickup {row['pickup_rate']:.2f}  collision {row['collision_rate']:.2f}  "
                f"return {row['mean_return']:+.3f}" + ("" if task is None else f"  task {task:+.3f}"),
                flush=True,
            )

    class Driver(BaseCallback):
        def _on_training_start(self) -> None:
            self.next_eval = eval_every_steps
            self.t0 = time.perf_counter()

        def _on_step(self) -> bool:
            now = time.perf_counter()
            clock["train_s"] += now - self.t0
            self.t0 = now
            if self.num_timesteps >= self.next_eval:
                run_eval(self.num_timesteps)
                self.next_eval += eval_every_steps
                self.t0 = time.perf_counter()
                if clock["hit"] is not None:
                    clock["reason"] = "threshold"
                    return False
            if clock["train_s"] >= budget_s:
                clock["reason"] = "budget"
                return False
            return True

        def _on_rollout_start(self) -> None:  # the update just done counts as training time
            now = time.perf_counter()
            clock["train_s"] += now - self.t0
            self.t0 = now

    t_start = time.perf_counter()
    run_eval(0)
    model.learn(total_timesteps=10**12, callback=Driver(), progress_bar=False)
    total_wall = time.perf_counter() - t_start
    env_steps = int(model.num_timesteps)
    hit = clock["hit"]
    venv.close()
    return dict(
        benchmark=benchmark,
        date=time.strftime("%Y-%m-%d %H:%M:%S"),
        config=dict(
            budget_s=budget_s,
            seed=seed,
            eval_every_steps=eval_every_steps,
            eval_episodes=eval_episodes,
            eval_seeds=f"reset(seed={EVAL_SEED_BASE} + i), i < {eval_episodes}",
            success_threshold=success_threshold,
            patience=patience,
            n_envs=n_envs,
            vec_env=vec_env,
            env=env,
            sb3=dict(
                hp,
                n_steps=n_steps,
                policy="MlpPolicy, pi/vf (64, 64) tanh, separate",
                normalize_obs=normalize_obs,
                torch_threads=threads,
                device="cpu",
            ),
        ),
        versions=versions,
        device=device_info(note),
        env_steps_per_s_random=env_rate,
        loadavg_start=load0,
        loadavg_end=os.getloadavg(),
        train_steps_per_s=env_steps / clock["train_s"] if clock["train_s"] > 0 else None,
        evals=evals,
        stop_reason=clock["reason"],
        time_to_threshold_s=None if hit is None else hit["wall_s"],
        steps_to_threshold=None if hit is None else hit["env_steps"],
        censored_at_budget_s=None if hit is not None else budget_s,
        env_steps=env_steps,
        wall_s=clock["train_s"],
        eval_wall_s=clock["eval_s"],
        total_wall_s=total_wall,
    )


def parser(doc: str, out: str | None) -> argparse.ArgumentParser:
    """The options both peers' commands share (``out``: the default JSON file, None: none written)."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--budget-s", type=float, default=600.0, help="training seconds (evals excluded)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-every", type=int, default=10_000, help="env steps between evals")
    ap.add_argument("--eval-episodes", type=int, default=16)
    ap.add_argument("--threshold", type=float, default=0.9, help="success rate that stops the run")
    ap.add_argument("--patience", type=int, default=3, help="consecutive evals at the threshold")
    ap.add_argument("--max-steps", type=int, default=200, help="episode truncation")
    ap.add_argument("--n-envs", type=int, default=1, help="envs in one DummyVecEnv")
    ap.add_argument(
        "--env-rate-s", type=float, default=10.0, help="seconds of the random-action rate (0: skip)"
    )
    ap.add_argument("--note", default=None, help="stored with the device, e.g. 'shared CPU'")
    ap.add_argument("--out", default=out, help="JSON file to write")
    return ap


def run_settings(args: argparse.Namespace) -> dict:
    """`train_sb3`'s settings from `parser`'s options."""
    return dict(
        budget_s=args.budget_s,
        seed=args.seed,
        eval_every_steps=args.eval_every,
        eval_episodes=args.eval_episodes,
        success_threshold=args.threshold,
        patience=args.patience,
        n_envs=args.n_envs,
        env_rate_s=args.env_rate_s,
        note=args.note,
    )


def finish(res: dict, title: str, out: str | None, benchmark: str) -> dict:
    """Prints a peer's run and writes its record to ``out`` (if given) as a ``benchmark`` result of the
    one schema (`winjax.bench.provenance`), whole or not at all."""
    from winjax.bench import provenance

    last, d = res["evals"][-1], res["device"]
    print(f"{title} on {d['device']} ({d['processor']})")
    if res["env_steps_per_s_random"] is not None:
        print(f"  random-action env rate: {res['env_steps_per_s_random']:,.0f} steps/s")
    print(
        f"  training: {res['env_steps']:,d} env steps in {res['wall_s']:.0f} s = {res['train_steps_per_s']:,.0f} "
        f"steps/s (evals {res['eval_wall_s']:.0f} s more)"
    )
    task = last["mean_task_return"]
    ret = f"return {last['mean_return']:+.3f}" if task is None else f"task return {task:+.3f}"
    print(
        f"  last eval: success {last['success_rate']:.2f}, pickup {last['pickup_rate']:.2f}, "
        f"collision {last['collision_rate']:.2f}, {ret}"
    )
    if res["time_to_threshold_s"] is not None:
        print(
            f"  time to threshold: {res['time_to_threshold_s']:.0f} s ({res['steps_to_threshold']:,d} steps)"
        )
    else:
        print(f"  threshold not reached: censored at the budget ({res['config']['budget_s']:.0f} s)")
    if out:
        stamp = provenance.stamp(benchmark, device=f"CPU ({d['cpu_count']} cores, {d['processor']})")
        stamp["versions"] = {**stamp["versions"], **res["versions"]}
        provenance.write_result(out, {**res, "device_detail": d, **stamp})
        print(f"  wrote {out}")
    return res


__all__ = [
    "EVAL_SEED_BASE",
    "SB3_DEFAULTS",
    "device_info",
    "evaluate",
    "finish",
    "measure_env_rate",
    "parser",
    "train_sb3",
]
