"""Physics backends behind one interface: MJX (GPU) and C MuJoCo through threaded rollout (CPU).

Both take and return a state with the fields ``qpos, qvel, ctrl, eq_active, mocap_pos, mocap_quat,
sensordata, time`` (``mjx.Data`` has them; the C backend's ``CState`` mirrors them), so the
environment above never knows which one runs.
"""

from winjax.physics.base import Physics, make_physics
from winjax.physics.cmujoco import CState

__all__ = ["CState", "Physics", "make_physics"]
