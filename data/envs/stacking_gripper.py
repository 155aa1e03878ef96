"""The pick-and-place mechanism of the stacking scene: a force-limited gripper with a fixed time budget.

The gripper is not a body: it acts on the picked block through ``data.xfrc_applied`` (a force and torque at the
block's centre of mass), recomputed every physics step by three servos, each saturated at a force limit:

- horizontal: a velocity servo, ``F_xy = KD_XY (v_ref - v)``, norm clipped to ``F_XY_MAX``;
- vertical: a position servo, ``F_z = KP_Z (z_ref - z) + KD_Z (vz_ref - vz)``, clipped to ``F_Z_MAX``;
- orientation: a servo that turns the block to stand on its nearest flat face, clipped to ``TAU_MAX``.

A pick-and-place follows one fixed schedule: lift for ``T_LIFT`` to a carry height above the tallest other block,
carry for ``T_CARRY`` along a minimum-jerk velocity profile from the block to the place point, then lower straight
down at ``V_LOWER`` until the block rests on something (a contact whose normal is near vertical) or ``T_LOWER_MAX``
has passed, and release. Nothing in it depends on the mass, so mass acts only through the physics: a block of
mass ``m`` accelerates at most at ``F_XY_MAX / m``, so a heavy block carried far cannot follow the velocity profile
and is still short of the place point when the carry time is up (it is lowered where it is). A heavy block also
lifts more slowly (``F_Z_MAX - m g`` is smaller), so it may clip the blocks it passes. Then the physics runs until
every block is at rest (see ``settle``).
"""

from __future__ import annotations

import math

import data.envs.stacking_gl  # noqa: F401  (must precede mujoco: picks the headless GL backend)

# isort: split
import mujoco
import numpy as np

from data.envs.stacking_scene import BLOCK_SIZE, SceneIds

F_XY_MAX = 3.0  # N, horizontal force limit (a 3 kg block accelerates at most at 1 m/s^2)
KD_XY = 60.0  # N s/m, horizontal velocity-servo gain
F_Z_MAX = 45.0  # N, vertical force limit (lifts the heaviest test block, 3 kg, against 29.4 N of gravity)
KP_Z = 2000.0  # N/m, vertical position gain
KD_Z = 60.0  # N s/m, vertical damping gain
KP_ROT = 0.5  # N m/rad, orientation gain
KD_ROT = 0.02  # N m s/rad, orientation damping
TAU_MAX = 1.0  # N m, torque limit
T_LIFT = 0.35  # s, lift duration
T_CARRY = 0.5  # s, carry duration (the fixed time budget that heavy blocks cannot meet on long moves)
V_LOWER = 0.25  # m/s, lowering speed
T_LOWER_MAX = 1.5  # s, lowering gives up (and releases) after this long
CARRY_CLEARANCE = 0.75 * BLOCK_SIZE  # m, gap between the carried block's bottom and the tallest other block
PICK_UNDER = 0.5 * BLOCK_SIZE  # m, a block is "under" the pick point within this horizontal distance
PICK_RADIUS = 1.0 * BLOCK_SIZE  # m, farthest horizontal distance at which a pick still binds the nearest block
SUPPORT_NORMAL_Z = 0.7  # |z| of a contact normal above which the contact counts as support from below
SETTLE_SPEED = 0.005  # m/s, a block is at rest below this linear speed...
SETTLE_SPIN = 0.05  # rad/s, ...and this angular speed
SETTLE_STEPS = 10  # consecutive physics steps at rest that end the settling
SETTLE_MAX_TIME = 3.0  # s, settling cap


def min_jerk(s: float) -> tuple[float, float]:
    """Minimum-jerk profile at phase ``s`` in [0, 1]: (fraction of the way, its derivative with respect to s)."""
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


def bind_block(pick_xy: np.ndarray, block_pos: np.ndarray) -> int:
    """The block a pick at ``pick_xy`` (2,) m binds: the topmost one under the point, else the nearest within
    ``PICK_RADIUS``, else -1. ``block_pos`` is (m, 3) m; blocks that fell below the table top cannot be picked."""
    dist = np.linalg.norm(block_pos[:, :2] - pick_xy, axis=1)  # (m,)
    dist[block_pos[:, 2] <= 0.0] = np.inf
    under = np.flatnonzero(dist <= PICK_UNDER)
    if under.size:
        return int(under[np.argmax(block_pos[under, 2])])
    nearest = int(np.argmin(dist))
    return nearest if dist[nearest] <= PICK_RADIUS else -1


class ContactRecorder:
    """Accumulates which blocks touched during a step from MuJoCo's contact list (geoms mapped to blocks)."""

    def __init__(self, geom_block: np.ndarray, num_blocks: int) -> None:
        self.geom_block = geom_block  # (ngeom,) block index of each geom, -1 for the table and floor
        self.touched = np.zeros((num_blocks, num_blocks), dtype=bool)  # (m, m)

    def record(self, data: mujoco.MjData) -> None:
        """Add the block-block contacts of ``data``'s current contact list."""
        if data.ncon == 0:
            return
        pairs = self.geom_block[data.contact.geom]  # (ncon, 2)
        pairs = pairs[(pairs >= 0).all(axis=1) & (pairs[:, 0] != pairs[:, 1])]
        self.touched[pairs[:, 0], pairs[:, 1]] = True
        self.touched[pairs[:, 1], pairs[:, 0]] = True


class Gripper:
    """Moves one block of a compiled stacking model by the schedule in the module docstring."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, ids: SceneIds) -> None:
        self.model, self.data, self.ids = model, data, ids
        self.physics_steps = 0  # physics steps run so far (each step's share goes into info["physics_steps"])

    def block_pos(self) -> np.ndarray:
        """World positions (m, 3) m of the block centres."""
        return self.data.xpos[self.ids.body]

    def block_speeds(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear (m,) m/s and angular (m,) rad/s speeds of the blocks."""
        vel = self.data.qvel[self.ids.qvel[:, None] + np.arange(6)]  # (m, 6): free joint linear, angular
        return np.linalg.norm(vel[:, :3], axis=1), np.linalg.norm(vel[:, 3:], axis=1)

    def _step(self, contacts: ContactRecorder) -> None:
        mujoco.mj_step(self.model, self.data)
        contacts.record(self.data)
        self.physics_steps += 1

    def _push(self, block: int, v_ref_xy: np.ndarray, z_ref: float, vz_ref: float, axes: list[int]) -> None:
        # Scalar maths: this runs every physics step, where numpy's per-call overhead would dominate.
        body, dof = self.ids.body[block], self.ids.qvel[block]
        vx, vy, vz = self.data.qvel[dof:dof + 3]  # free joint: world linear velocity, then body angular velocity
        fx, fy = KD_XY * (v_ref_xy[0] - vx), KD_XY * (v_ref_xy[1] - vy)
        scale = min(1.0, F_XY_MAX / max(math.hypot(fx, fy), 1e-12))
        fz = min(max(KP_Z * (z_ref - self.data.xpos[body, 2]) + KD_Z * (vz_ref - vz), -F_Z_MAX), F_Z_MAX)
        rot = self.data.xmat[body].reshape(3, 3)
        torque = KP_ROT * _tilt(rot, axes) - KD_ROT * (rot @ self.data.qvel[dof + 3:dof + 6])
        norm = math.hypot(*torque)
        if norm > TAU_MAX:
            torque *= TAU_MAX / norm
        self.data.xfrc_applied[body] = (fx * scale, fy * scale, fz, *torque)

    def _supported(self, block: int) -> bool:
        data = self.data
        if data.ncon == 0:
            return False
        mine = (self.ids.geom_block[data.contact.geom] == block).any(axis=1)  # (ncon,)
        return bool((np.abs(data.contact.frame[mine, 2]) > SUPPORT_NORMAL_Z).any())

    def pick_and_place(self, block: int, place_xy: np.ndarray, contacts: ContactRecorder) -> None:
        """Carry ``block`` towards ``place_xy`` (2,) m, lower it, release it (the scene is not yet settled)."""
        body = self.ids.body[block]
        start = self.data.xpos[body].copy()  # (3,) m
        others = np.delete(self.block_pos(), block, axis=0)
        top = others[:, 2].max(initial=0.0) + BLOCK_SIZE / 2  # m, tallest other top (>= half a block width)
        z_carry = top + CARRY_CLEARANCE + BLOCK_SIZE / 2
        # Axes that may point up when the block stands on a flat face: any for a cube, only its own for a cylinder.
        is_cube = bool(self.model.geom_contype[self.ids.geoms[block, 0]])  # column 0 is the cube shape
        axes = [0, 1, 2] if is_cube else [2]
        dt = self.model.opt.timestep
        for k in range(round(T_LIFT / dt)):
            frac, rate = min_jerk((k + 1) * dt / T_LIFT)
            z_ref = start[2] + frac * (z_carry - start[2])
            self._push(block, np.zeros(2), z_ref, rate * (z_carry - start[2]) / T_LIFT, axes)
            self._step(contacts)
        carry_from = self.data.xpos[body, :2].copy()
        for k in range(round(T_CARRY / dt)):
            _, rate = min_jerk((k + 1) * dt / T_CARRY)
            self._push(block, rate * (place_xy - carry_from) / T_CARRY, z_carry, 0.0, axes)
            self._step(contacts)
        for k in range(round(T_LOWER_MAX / dt)):
            self._push(block, np.zeros(2), z_carry - V_LOWER * (k + 1) * dt, -V_LOWER, axes)
            self._step(contacts)
            if self._supported(block):
                break
        self.data.xfrc_applied[body] = 0.0

    def settle(self, contacts: ContactRecorder) -> bool:
        """Run the physics until every block is at rest for ``SETTLE_STEPS`` steps; False if the cap came first."""
        calm = 0
        for _ in range(round(SETTLE_MAX_TIME / self.model.opt.timestep)):
            self._step(contacts)
            speed, spin = self.block_speeds()
            calm = calm + 1 if (speed < SETTLE_SPEED).all() and (spin < SETTLE_SPIN).all() else 0
            if calm >= SETTLE_STEPS:
                return True
        return False


def _tilt(rot: np.ndarray, axes: list[int]) -> np.ndarray:
    """World rotation vector (3,) rad that turns the block axis (of ``axes``) nearest to vertical exactly vertical.

    Standing on any flat face is upright, so the servo never flips a block that is upside down, and the heading
    is left free.
    """
    j = max(axes, key=lambda a: abs(rot[2, a]))
    sign = 1.0 if rot[2, j] >= 0 else -1.0
    ax, ay, az = sign * rot[0, j], sign * rot[1, j], sign * rot[2, j]  # that axis, pointing up
    sin = math.hypot(ax, ay)  # |axis x z|, the turn is about (ay, -ax, 0)
    if sin < 1e-9:
        return np.zeros(3)
    angle = math.atan2(sin, az)
    return np.array([ay * angle / sin, -ax * angle / sin, 0.0])
