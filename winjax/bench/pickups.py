"""Pickups away from the demonstration's: which grasp weld they turn on and whether the window then
hits the arm.

For each bundled demonstration, ``--envs`` copies start ``--back`` control steps before its pickup and
replay its actions with Gaussian noise of ``--sigma`` (in action units) until they pick the window up,
then replay them exactly (``--noisy-carry`` keeps the noise on) for ``--after`` steps. Counted per
demonstration: the pickups, the weld each turned on against the demonstration's own, how far the arm's
joints were from the demonstration's at its pickup, and the collisions within ``--after`` steps of the
pickup (the demonstration's own pickup is checked the same way), and the turn the weld gives the
window at each pickup, for those that then hit the arm and those that did not; and whether the
demonstration's own actions, replayed whole, install under the grasp, and with ``--grasp hold`` how
far from the tool face its pickups hold the window. It separates what a
learner's own grasps do to the carry from what its policy does after them. ``--weld-solref`` replays
them in a scene whose grasp weld pulls the window onto the tool face more slowly (MuJoCo's time
constant and damping ratio), to see how much of it is the weld's snap; ``--grasp hold`` replays them
with a weld that holds the window where the tool met it (``EnvConfig.grasp``).

    python -m winjax.bench.pickups --sigma 0.3 --back 300 --after 60     # the 2-core CPU figure
"""

from __future__ import annotations

import argparse

import numpy as np

from winjax.bench import provenance
from winjax.checks import COUNT, POSITIVE, check
from winjax.env.config import GRASPS


def probe(
    sigma: float,
    back: int,
    after: int,
    envs: int,
    noisy_carry: bool = False,
    demos=None,
    episodes=None,
    weld_solref: tuple[float, float] | None = None,
    grasp: str = "snap",
) -> list[dict]:
    """One row per demonstration (see the module's docstring): ``episodes`` of ``demos`` (default: all
    of the bundled set), in the scene as built or with the grasp weld's ``weld_solref``, and the pickup
    rule ``grasp`` (`EnvConfig.grasp`)."""
    import jax
    import jax.numpy as jnp

    from winjax.demos.bundled import load_bundled
    from winjax.demos.replay import replay
    from winjax.env import EnvConfig, core, make_env
    from winjax.scene.config import SceneConfig

    scene = SceneConfig() if weld_solref is None else SceneConfig(weld_solref=tuple(weld_solref))
    env = make_env(EnvConfig.paper(backend="c", scene=scene, grasp=grasp))
    demos = load_bundled() if demos is None else demos
    step = jax.jit(jax.vmap(lambda s, a: core.step(env, s, a)))
    built = np.asarray(env.consts.eq_data[env.scene.ids.weld_eqs[0], 3:10])
    rows = []
    episodes = list(range(demos.num_episodes)) if episodes is None else list(episodes)
    for e, r in zip(episodes, replay(env, demos, episodes), strict=True):
        if not r.grasped.any():
            raise ValueError(f"demonstration {e}: never picks the window up")
        t_pick = int(np.argmax(r.grasped))
        demo_weld = int(r.eq_active[t_pick].argmax())
        actions = demos.episode(e)["actions"]
        t0 = max(t_pick - back, 0)
        state = jax.tree.map(lambda x: jnp.stack([x] * envs), r.state(env, t0))
        rng = np.random.default_rng(e)
        picked_at = np.full(envs, -1)
        collided_at = np.full(envs, -1)
        weld = np.full(envs, -1)
        q_dist = np.full(envs, np.nan)
        snap = np.full(envs, np.nan)
        offset = np.full(envs, np.nan)
        for t in range(t0 + 1, min(t0 + 1 + 2 * back + after, len(actions))):
            noise = sigma * rng.standard_normal((envs, 7)).astype(np.float32)
            if not noisy_carry:
                noise = np.where(np.asarray(state.task.grasped)[:, None], 0.0, noise)
            state = step(state, jnp.asarray(actions[t] + noise))
            grasped, collided = np.asarray(state.task.grasped), np.asarray(state.task.collided)
            new = (picked_at < 0) & grasped
            picked_at[new] = t
            weld[new] = np.asarray(state.physics.eq_active)[new].argmax(1)
            q_dist[new] = np.linalg.norm(np.asarray(state.physics.qpos)[new, :7] - r.qpos[t_pick][:7], axis=1)
            snap[new] = snap_angle(env, state.physics)[new]
            if state.task.grip is not None:
                offset[new] = np.linalg.norm(np.asarray(state.task.grip)[new, :3] - built[:3], axis=1)
            collided_at[(collided_at < 0) & collided] = t
            if np.all((picked_at >= 0) & (t - picked_at >= after) | (collided_at >= 0)):
                break
        picked = picked_at >= 0
        soon = picked & (collided_at >= picked_at) & (collided_at - picked_at < after)
        kept = picked & ~soon
        rows.append(
            {
                "demo": e,
                "pickup_step": t_pick,
                "demo_steps": len(actions),
                "demo_weld": demo_weld,
                "demo_collides_after_pickup": bool(r.collided[t_pick : t_pick + after].any()),
                # The demonstration's own actions, replayed whole under this grasp.
                "demo_installs": bool(r.installed.any()),
                # With the hold grasp: how far from the tool face the pickups hold the window [m].
                "grip_offset_median": float(np.nanmedian(offset)) if np.isfinite(offset).any() else None,
                "picked": int(picked.sum()),
                "same_weld": int((picked & (weld == demo_weld)).sum()),
                "collided_before_pickup": int(
                    ((collided_at >= 0) & (~picked | (collided_at < picked_at))).sum()
                ),
                "collided_after_pickup": int(soon.sum()),
                "steps_to_collision": (collided_at - picked_at)[soon].tolist(),
                "joint_distance_at_pickup_median": float(np.nanmedian(q_dist)) if picked.any() else None,
                "demo_snap_deg": float(snap_angle(env, _forward(env, r.qpos[t_pick]))),
                "snap_deg_collided": np.round(snap[soon], 2).tolist(),
                "snap_deg_held": np.round(snap[kept], 2).tolist(),
            }
        )
    return rows


def snap_angle(env, phys) -> np.ndarray:
    """The rotation, in degrees, that the grasp weld nearer the window's pose makes the window turn
    through onto the tool face (what the pickup at ``phys`` sets off; ``phys`` batched or not)."""
    from winjax.env import geometry

    ids = env.scene.ids
    sd, qpos = np.asarray(phys.sensordata, np.float32), np.asarray(phys.qpos, np.float32)
    tool = sd[..., ids.sensor_ee_quat : ids.sensor_ee_quat + 4]
    window = qpos[..., ids.window_qpos + 3 : ids.window_qpos + 7]
    rel = np.asarray(geometry.quat_mul(geometry.quat_conj(tool), window))
    rel = rel / np.linalg.norm(rel, axis=-1, keepdims=True)
    # The welds' relative orientations are the half turns (0, 1, 0, 0) and (0, 0, 1, 0) (the scene's).
    dot = np.maximum(np.abs(rel[..., 1]), np.abs(rel[..., 2]))
    return np.degrees(2 * np.arccos(np.clip(dot, 0.0, 1.0)))


def _forward(env, qpos):
    """The C model's sensors at ``qpos`` (a replay keeps the state arrays, not the sensors)."""
    import mujoco

    m = env.scene.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    return d


def report(rows: list[dict], after: int) -> str:
    picked = sum(r["picked"] for r in rows)
    same = sum(r["same_weld"] for r in rows)
    soon = sum(r["collided_after_pickup"] for r in rows)
    lines = [
        f"demo {r['demo']}: {r['picked']} picked, {r['same_weld']} with its weld, "
        f"{r['collided_after_pickup']} collided within {after} steps "
        f"(the demo: {'yes' if r['demo_collides_after_pickup'] else 'no'}), joints "
        f"{r['joint_distance_at_pickup_median'] or float('nan'):.3f} rad from the demo's; its own "
        f"actions install under this grasp: {'yes' if r['demo_installs'] else 'no'}"
        + (
            f"; grips {r['grip_offset_median'] * 100:.1f} cm from the tool face"
            if r["grip_offset_median"] is not None
            else ""
        )
        for r in rows
    ]
    lines.append(
        f"all: {picked} pickups, {same} with the demonstration's weld, {soon} collided within {after} steps"
    )
    hit = [a for r in rows for a in r["snap_deg_collided"]]
    held = [a for r in rows for a in r["snap_deg_held"]]
    if hit and held:
        lines.append(
            f"the weld's turn at the pickup (median, quartiles): {_quartiles(hit)} deg where the window "
            f"then hit the arm, {_quartiles(held)} deg where it did not; the demonstrations' "
            f"{_quartiles([r['demo_snap_deg'] for r in rows])} deg"
        )
    return "\n".join(lines)


def _quartiles(xs) -> str:
    q = np.quantile(np.asarray(xs, float), [0.25, 0.5, 0.75])
    return f"{q[1]:.0f} ({q[0]:.0f}-{q[2]:.0f})"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sigma", type=float, default=0.3, help="action noise before the pickup (action units)")
    p.add_argument("--back", type=int, default=300, help="control steps before each demo's pickup to start")
    p.add_argument(
        "--after", type=int, default=60, help="control steps after a pickup to watch for collisions"
    )
    p.add_argument("--envs", type=int, default=16, help="noisy copies per demonstration")
    p.add_argument("--noisy-carry", action="store_true", help="keep the noise on after the pickup")
    p.add_argument(
        "--weld-solref",
        type=float,
        nargs=2,
        metavar=("TIMECONST", "DAMPRATIO"),
        help="the grasp weld's solref (default: the scene's, 0.02 1)",
    )
    p.add_argument("--grasp", choices=GRASPS, default="snap", help="the pickup rule (EnvConfig.grasp)")
    p.add_argument("--out", default=provenance.default_out("pickups.json"))
    args = p.parse_args(argv)
    check("--sigma", args.sigma, POSITIVE)
    for name in ("back", "after", "envs"):
        check(f"--{name}", getattr(args, name), COUNT)
    rows = probe(
        args.sigma,
        args.back,
        args.after,
        args.envs,
        args.noisy_carry,
        weld_solref=args.weld_solref,
        grasp=args.grasp,
    )
    fields = ("sigma", "back", "after", "envs", "noisy_carry", "weld_solref", "grasp")
    config = {k: getattr(args, k) for k in fields}
    provenance.write_result(args.out, {**provenance.stamp("pickups"), "config": config, "rows": rows})
    print(report(rows, args.after))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
