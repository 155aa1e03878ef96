"""The MuJoCo model of the block-stacking scene, built with ``MjSpec`` for any number of blocks.

A square table seen by one fixed camera, and ``num_blocks`` free bodies. Each block body carries two geoms, a cube
and a cylinder of the same width; per episode one is switched on (collides, drawn in group 0) and the other off
(no collisions, drawn only in the hidden group 3), so class, colour and mass change at reset without recompiling
the model or rebuilding the renderer.

Frames: MuJoCo works in metres with the table top at ``z = 0``. The *table frame* that actions and ``info`` use
maps the table top to ``x, y`` in [-1, 1] and measures heights in block widths (see ``to_table_frame``).
"""

from __future__ import annotations

from dataclasses import dataclass

import data.envs.stacking_gl  # noqa: F401  (must precede mujoco: picks the headless GL backend)

# isort: split
import mujoco
import numpy as np

from data.envs.mujoco_views import lean_visuals

BLOCK_SIZE = 0.05  # m, cube edge = cylinder diameter = cylinder height
TABLE_HALF = 0.2  # m, half the side of the usable table top (table frame +-1), 4 block widths
TABLE_THICKNESS = 0.02  # m
TABLE_RIM = 0.03  # m, table wider than the usable top so that blocks near the edge still rest on it
TIMESTEP = 0.004  # s, physics step
SOLVER_ITERATIONS = 50  # Newton iterations per step at most (the solver stops early once converged)
IMPRATIO = 10.0  # friction-to-normal impedance ratio (elliptic cones): firmer friction, leaning blocks creep less
BLOCK_FRICTION = (0.9, 0.005, 0.0001)  # sliding, torsional, rolling coefficients
ANGULAR_DAMPING = 0.002  # N m s/rad on each block's rotation: rolling resistance (a cylinder on its rim stops)
ACTIVE_GROUP = 0  # geom group drawn by the camera
HIDDEN_GROUP = 3  # geom group of the switched-off shape of each block (not drawn by default)
CAMERA_NAME = "front"
# The camera frames every place a block can reach (table frame |x|, |y| <= 0.9, plus half a block) with a narrow
# field of view, so that near and far blocks differ little in size: a block covers ~55 pixels of a 64x64 frame.
CAMERA_POS = (0.0, -0.37, 0.75)  # m
CAMERA_TARGET = (0.0, 0.0, 0.02)  # m, point the camera looks at
CAMERA_FOVY = 34.0  # degrees
# A black table and floor under a directional light: the background is one flat colour, as in the sprite scenes.
# Slot Attention segments blocks on it (perception/README.md); on a beige or mid-grey table it paints the background
# with every slot and segments no block.
TABLE_RGBA = (0.0, 0.0, 0.0, 1.0)
FLOOR_RGBA = TABLE_RGBA

CLASS_NAMES = ("cube", "cylinder")
#: Block colours, RGB in [0, 1]; chosen far apart so that 64x64 images keep them distinct.
PALETTE: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.10, 0.10),
    "green": (0.10, 0.70, 0.15),
    "blue": (0.10, 0.25, 0.90),
    "yellow": (0.95, 0.85, 0.10),
    "magenta": (0.85, 0.15, 0.80),
    "cyan": (0.10, 0.80, 0.85),
    "orange": (0.98, 0.50, 0.05),
    "white": (0.95, 0.95, 0.95),
}
COLOUR_NAMES = tuple(PALETTE)


@dataclass(frozen=True)
class SceneIds:
    """Ids of the compiled model that the scene code indexes with (one entry per block slot)."""

    body: np.ndarray  # (m,) int, body id of each block
    geoms: np.ndarray  # (m, 2) int, geom id of each block's shape, columns in CLASS_NAMES order
    qpos: np.ndarray  # (m,) int, address of each block's free joint in qpos (7 values)
    qvel: np.ndarray  # (m,) int, address of each block's free joint in qvel (6 values)
    geom_block: np.ndarray  # (ngeom,) int, block index of every geom, -1 for table and floor
    camera: int


def look_at_quat(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Quaternion of a MuJoCo camera at ``pos`` looking at ``target`` with the world z axis up."""
    forward = (target - pos) / np.linalg.norm(target - pos)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    mat = np.stack([right, up, -forward], axis=1)  # (3, 3) columns: camera x, y, z (it looks along -z)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat


def build_model(num_blocks: int, height: int, width: int, *, lean: bool = True) -> mujoco.MjModel:
    """Compile the scene with ``num_blocks`` block slots for ``height x width`` images.

    ``lean`` sets the cheap render settings (offscreen buffer of the image size, no multisampling, no shadow map);
    ``lean=False`` keeps MuJoCo's defaults, which the speed benchmark uses as its baseline.
    """
    spec = mujoco.MjSpec()
    spec.modelname = f"stacking_{num_blocks}"
    spec.option.timestep = TIMESTEP
    spec.option.iterations = SOLVER_ITERATIONS
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    lean_visuals(spec, height, width, lean)

    world = spec.worldbody
    world.add_light(name="sun", pos=(0.2, -0.3, 1.5), dir=(-0.15, 0.25, -1.0), diffuse=(0.6, 0.6, 0.6),
                    castshadow=not lean, type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(2.0, 2.0, 0.1),
                   pos=(0.0, 0.0, -0.5), rgba=FLOOR_RGBA)
    half = TABLE_HALF + TABLE_RIM
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=(half, half, TABLE_THICKNESS / 2),
                   pos=(0.0, 0.0, -TABLE_THICKNESS / 2), rgba=TABLE_RGBA, friction=BLOCK_FRICTION)
    cam_pos = np.asarray(CAMERA_POS)
    world.add_camera(name=CAMERA_NAME, pos=cam_pos, quat=look_at_quat(cam_pos, np.asarray(CAMERA_TARGET)),
                     fovy=CAMERA_FOVY)

    r = BLOCK_SIZE / 2
    for i in range(num_blocks):
        body = world.add_body(name=f"block{i}", pos=(0.0, 0.0, r))
        body.add_freejoint(name=f"block{i}_joint")
        body.explicitinertial = True  # mass and inertia are set per episode (see set_block_mass)
        body.mass = 1.0
        body.inertia = (1e-3, 1e-3, 1e-3)
        body.add_geom(name=f"block{i}_cube", type=mujoco.mjtGeom.mjGEOM_BOX, size=(r, r, r), friction=BLOCK_FRICTION)
        body.add_geom(name=f"block{i}_cylinder", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(r, r, 0.0),
                      friction=BLOCK_FRICTION)
    model = spec.compile()
    for i in range(num_blocks):
        dof = model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"block{i}_joint")]
        model.dof_damping[dof + 3:dof + 6] = ANGULAR_DAMPING
    return model


def scene_ids(model: mujoco.MjModel, num_blocks: int) -> SceneIds:
    """Look up the ids of the block bodies, geoms and joints by name."""
    obj = mujoco.mjtObj
    body = np.array([mujoco.mj_name2id(model, obj.mjOBJ_BODY, f"block{i}") for i in range(num_blocks)])
    geoms = np.array([[mujoco.mj_name2id(model, obj.mjOBJ_GEOM, f"block{i}_{c}") for c in CLASS_NAMES]
                      for i in range(num_blocks)])
    joints = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, f"block{i}_joint") for i in range(num_blocks)]
    geom_block = np.full(model.ngeom, -1)
    for i, row in enumerate(geoms):
        geom_block[row] = i
    return SceneIds(body=body, geoms=geoms, qpos=model.jnt_qposadr[joints].copy(), qvel=model.jnt_dofadr[joints].copy(),
                    geom_block=geom_block, camera=mujoco.mj_name2id(model, obj.mjOBJ_CAMERA, CAMERA_NAME))


def block_inertia(class_name: str, mass: float) -> np.ndarray:
    """Principal moments of inertia (kg m^2) of a solid block of ``mass`` kg about its centre."""
    s = BLOCK_SIZE
    if class_name == "cube":
        return np.full(3, mass * s**2 / 6)
    r = s / 2
    side = mass * (3 * r**2 + s**2) / 12
    return np.array([side, side, mass * r**2 / 2])


def configure_blocks(model: mujoco.MjModel, data: mujoco.MjData, ids: SceneIds, classes: np.ndarray,
                     colours: np.ndarray, masses: np.ndarray) -> None:
    """Switch on each block's shape, paint it and give it its mass; then refresh the model's derived constants."""
    for i, (cls, colour, mass) in enumerate(zip(classes, colours, masses, strict=True)):
        on, off = ids.geoms[i, cls], ids.geoms[i, 1 - cls]
        model.geom_contype[on] = model.geom_conaffinity[on] = 1
        model.geom_contype[off] = model.geom_conaffinity[off] = 0
        model.geom_group[on], model.geom_group[off] = ACTIVE_GROUP, HIDDEN_GROUP
        model.geom_rgba[on] = (*PALETTE[COLOUR_NAMES[colour]], 1.0)
        model.geom_rgba[off] = (0.0, 0.0, 0.0, 0.0)
        model.body_mass[ids.body[i]] = mass
        model.body_inertia[ids.body[i]] = block_inertia(CLASS_NAMES[cls], mass)
    # The constraint solver's regularisation uses inverse weights derived from the masses.
    mujoco.mj_setConst(model, data)


# Table frame: x, y in [-1, 1] over the table top, z and heights in block widths above the table.


def to_table_frame(pos: np.ndarray) -> np.ndarray:
    """World positions (..., 3) in metres -> table frame (x / TABLE_HALF, y / TABLE_HALF, z / BLOCK_SIZE)."""
    return pos / np.array([TABLE_HALF, TABLE_HALF, BLOCK_SIZE])


def from_table_frame(pos: np.ndarray) -> np.ndarray:
    """Inverse of ``to_table_frame``."""
    return pos * np.array([TABLE_HALF, TABLE_HALF, BLOCK_SIZE])


def project(model: mujoco.MjModel, data: mujoco.MjData, camera: int, points: np.ndarray, height: int,
            width: int) -> np.ndarray:
    """Pixel coordinates (row, col) (n, 2) float of world points (n, 3) seen by ``camera`` (after ``mj_forward``)."""
    cam_pos, cam_mat = data.cam_xpos[camera], data.cam_xmat[camera].reshape(3, 3)
    local = (points - cam_pos) @ cam_mat  # (n, 3) in camera axes: x right, y up, -z forward
    focal = height / 2 / np.tan(np.deg2rad(model.cam_fovy[camera]) / 2)  # pixels
    col = width / 2 + focal * local[:, 0] / -local[:, 2]
    row = height / 2 - focal * local[:, 1] / -local[:, 2]
    return np.stack([row, col], axis=1)
