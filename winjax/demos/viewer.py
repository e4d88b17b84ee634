"""Recording a person's demonstrations in the MuJoCo viewer (needs a display).

In the viewer: double-click the yellow marker sphere to select it, then Ctrl + right-drag moves it
(Ctrl + left-drag turns it). Bring it onto the tool (the dark suction plate) to bind; the arm then
follows the marker. Bring the tool to the window (it is picked up automatically), then carry the
window into the green opening: the recording is saved when the window is installed. Keys:

    keypad 8 / 2, 4 / 6, 9 / 3   nudge the marker by 1 cm along -x / +x, -y / +y, +z / -z
    Backspace                    discard this recording and start again
    Escape (or close)            quit
"""

from __future__ import annotations

import time

import jax
import numpy as np

from winjax.demos.recorder import Recording, record_episode
from winjax.demos.teleop import TeleopConfig
from winjax.env import core

# GLFW key codes.
KEY_BACKSPACE, KEY_ESCAPE = 259, 256
_NUDGE = {328: (-1, 0, 0), 322: (1, 0, 0), 324: (0, -1, 0), 326: (0, 1, 0), 329: (0, 0, 1), 323: (0, 0, -1)}


def _mirror(env, state, d) -> None:
    """Copies an env state into the viewer's MjData (the marker stays where the person holds it)."""
    import mujoco

    p = jax.device_get(state.physics)
    mid = env.scene.ids.marker_mocap
    d.qpos[:], d.qvel[:], d.ctrl[:] = p.qpos, p.qvel, p.ctrl
    d.eq_active[:] = p.eq_active
    keep = d.mocap_pos[mid].copy(), d.mocap_quat[mid].copy()
    d.mocap_pos[:], d.mocap_quat[:] = (
        np.asarray(p.mocap_pos).reshape(-1, 3),
        np.asarray(p.mocap_quat).reshape(-1, 4),
    )
    d.mocap_pos[mid], d.mocap_quat[mid] = keep
    mujoco.mj_forward(env.scene.mj_model, d)


def record_interactive(
    env,
    episodes: int = 1,
    seed: int = 0,
    teleop: TeleopConfig | None = None,
    max_steps: int | None = None,
    realtime: bool = True,
) -> list[Recording]:
    """Opens the viewer and records up to ``episodes`` successful demonstrations (start ``seed``, +1 each).

    Returns the installed recordings; discarded and failed ones are dropped (a failed one — collision
    or time limit — restarts the same start state).
    """
    import mujoco
    import mujoco.viewer

    m = env.scene.mj_model
    d = mujoco.MjData(m)
    mid = env.scene.ids.marker_mocap
    flags = {"discard": False, "quit": False}

    def on_key(keycode: int) -> None:
        if keycode == KEY_BACKSPACE:
            flags["discard"] = True
        elif keycode == KEY_ESCAPE:
            flags["quit"] = True
        elif keycode in _NUDGE:
            d.mocap_pos[mid] += 0.01 * np.asarray(_NUDGE[keycode], float)

    kept: list[Recording] = []
    dt = env.config.scene.control_dt
    with mujoco.viewer.launch_passive(m, d, key_callback=on_key) as viewer:
        k = seed
        while len(kept) < episodes and viewer.is_running() and not flags["quit"]:
            state = core.reset(env, jax.random.key(k))
            with viewer.lock():
                mujoco.mj_resetDataKeyframe(m, d, 0)
                _mirror(env, state, d)
            viewer.sync()
            flags["discard"] = False
            t0 = time.perf_counter()

            def source(step, view):
                with viewer.lock():
                    return d.mocap_pos[mid].copy(), d.mocap_quat[mid].copy()

            def on_step(new_state, mpos, mquat, t0=t0):
                with viewer.lock():
                    _mirror(env, new_state, d)
                viewer.sync()
                if realtime:
                    lag = t0 + float(new_state.step) * dt - time.perf_counter()
                    if lag > 0:
                        time.sleep(lag)

            rec = record_episode(
                env,
                source,
                state,
                teleop=teleop,
                max_steps=max_steps,
                seed=k,
                should_stop=lambda: flags["discard"] or flags["quit"] or not viewer.is_running(),
                on_step=on_step,
            )
            print(f"recording from seed {k}: {rec.status} after {rec.steps} steps", flush=True)
            if rec.ok:
                kept.append(rec)
                k += 1
    return kept
