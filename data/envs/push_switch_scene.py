"""The MuJoCo model of the Push & Switch scene, built with ``MjSpec`` for any number of boxes and switches.

A square table seen by one fixed camera; an end effector (a palm with two fingers) on three slide joints, driven
by force-limited position servos and held against gravity; ``num_push`` boxes, each on x, y, z slides and a yaw
hinge (it slides and turns on the table but cannot tip over); ``num_switch`` switches, each a fixed base with a
lever on a hinge about the y axis. Like the stacking scene, every box carries a cube and a cylinder geom and
every lever head a cube and a sphere, one switched on per episode, so shape, colour, mass and friction change at
reset without recompiling.

Latent parameters act through the physics: a box's mass is its body mass and its friction coefficient the
sliding friction of its contact with the table (the box geom has the higher contact priority, so its
coefficient is the one used); a switch's mass is its lever's mass (a heavier lever is harder to lift past
upright) and its friction the dry friction (``frictionloss``) of its hinge.

Frames: metres in MuJoCo with the table top at ``z = 0``; the *table frame* of actions and ``info`` maps the table
top to ``x, y`` in [-1, 1] and measures heights in box widths, as in the stacking scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import data.envs.stacking_gl  # noqa: F401  (must precede mujoco: picks the headless GL backend)

# isort: split
import mujoco
import numpy as np

from data.envs.mujoco_views import lean_visuals
from data.envs.stacking_scene import PALETTE, TABLE_RGBA, look_at_quat

BOX_SIZE = 0.05  # m, cube edge = cylinder diameter and height
TABLE_HALF = 0.25  # m, half the side of the usable table top (table frame +-1), 5 box widths
TABLE_THICKNESS = 0.02  # m
TIMESTEP = 0.004  # s
TABLE_FRICTION = (0.05, 0.005, 0.0001)  # below every box's coefficient: the box's own coefficient is used
# Latent parameters in the paper's abstract units, converted to physical ones.
BOX_MASS_UNIT = 0.05  # kg per mass unit: the paper's masses 1-13 give 0.05-0.65 kg boxes
LEVER_MASS_UNIT = 0.1  # kg per mass unit of a switch lever
HINGE_FRICTION_UNIT = 0.1  # N m of hinge dry friction per friction unit
# End effector
EFFECTOR_MASS = 0.3  # kg (palm and fingers)
SERVO_KP = 500.0  # N/m, position gain of each axis
SERVO_KV = 25.0  # N s/m, damping of each axis (about critical for the effector alone)
SERVO_FORCE = (12.0, 12.0, 3.0)  # N, force limit of the x, y, z axes (weak downwards: it cannot crush a box)
FINGER_KP = 100.0  # N/m, finger position gain
FINGER_FORCE = 4.0  # N
GAP_MAX = 0.05  # m, widest finger opening
FINGER_SIZE = (0.006, 0.01, 0.025)  # m, half sizes; the fingers' bottom is the effector's origin
PALM_SIZE = (0.012, 0.04, 0.006)  # m, half sizes, above the fingers
EFFECTOR_Z = (0.004, 0.2)  # m, range of the fingers' bottom above the table
# Switches: a base block with a lever hinged on top of it
BASE_SIZE = (0.02, 0.02, 0.01)  # m, half sizes
LEVER_LENGTH = 0.06  # m, hinge to head centre
LEVER_RADIUS = 0.005  # m
HEAD_SIZE = 0.012  # m, half size of the head (cube) and radius (sphere)
ANGLE_LIMIT = 0.6  # rad, the lever's hinge range is +-ANGLE_LIMIT about upright
HINGE_DAMPING = 0.002  # N m s/rad
LIMIT_SOLREF = (0.008, 1.0)  # stiffer stops than MuJoCo's default (0.02 s), so a push cannot bend a lever past them
CAMERA_NAME = "front"
CAMERA_POS = (0.0, -0.55, 0.95)  # m
CAMERA_TARGET = (0.0, 0.0, 0.0)  # m
CAMERA_FOVY = 36.0  # degrees
EFFECTOR_RGBA = (0.6, 0.6, 0.6, 1.0)
BASE_RGBA = (0.35, 0.35, 0.35, 1.0)

CLASS_NAMES = ("effector", "box", "switch")
SHAPE_NAMES = ("cube", "round")  # box: cube or cylinder; switch head: cube or sphere
COLOUR_NAMES = tuple(PALETTE)


@dataclass(frozen=True)
class SceneIds:
    """Ids of the compiled model that the scene code indexes with."""

    effector_body: int
    effector_qpos: np.ndarray  # (3,) qpos address of the x, y, z slides
    effector_qvel: np.ndarray  # (3,) their qvel address
    finger_qpos: np.ndarray  # (2,) qpos address of the left and right finger slides
    box_body: np.ndarray  # (P,)
    box_geoms: np.ndarray  # (P, 2) cube, cylinder
    box_qpos: np.ndarray  # (P,) address of the 4 box joints (x, y, z, yaw) in qpos and (same order) qvel
    box_qvel: np.ndarray  # (P,)
    base_body: np.ndarray  # (S,) body of each switch's base (moved per episode)
    lever_body: np.ndarray  # (S,)
    head_geoms: np.ndarray  # (S, 2) cube, sphere
    hinge: np.ndarray  # (S,) joint id of each lever hinge
    hinge_qpos: np.ndarray  # (S,)
    hinge_qvel: np.ndarray  # (S,)
    geom_object: np.ndarray  # (ngeom,) object index of every geom (0 effector, then boxes, then switches), -1 none
    camera: int


def build_model(num_push: int, num_switch: int, height: int, width: int, *, lean: bool = True) -> mujoco.MjModel:
    """Compile the scene with ``num_push`` box and ``num_switch`` switch slots for ``height x width`` images."""
    spec = mujoco.MjSpec()
    spec.modelname = f"push_switch_{num_push}_{num_switch}"
    spec.compiler.degree = False  # hinge ranges in rad
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    lean_visuals(spec, height, width, lean)
    world = spec.worldbody
    world.add_light(name="sun", pos=(0.2, -0.3, 1.5), dir=(-0.15, 0.25, -1.0), diffuse=(0.6, 0.6, 0.6),
                    castshadow=not lean, type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(2.0, 2.0, 0.1), pos=(0.0, 0.0, -0.5),
                   rgba=TABLE_RGBA)
    half = TABLE_HALF + BOX_SIZE
    world.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=(half, half, TABLE_THICKNESS / 2),
                   pos=(0.0, 0.0, -TABLE_THICKNESS / 2), rgba=TABLE_RGBA, friction=TABLE_FRICTION)
    cam_pos = np.asarray(CAMERA_POS)
    world.add_camera(name=CAMERA_NAME, pos=cam_pos, quat=look_at_quat(cam_pos, np.asarray(CAMERA_TARGET)),
                     fovy=CAMERA_FOVY)
    _add_effector(spec)
    r = BOX_SIZE / 2
    for i in range(num_push):
        body = world.add_body(name=f"box{i}", pos=(0.0, 0.0, r))
        for axis, name in (((1, 0, 0), "x"), ((0, 1, 0), "y"), ((0, 0, 1), "z")):
            body.add_joint(name=f"box{i}_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis)
        body.add_joint(name=f"box{i}_yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=(0, 0, 1))
        body.explicitinertial = True  # set per episode from the mass
        body.mass, body.inertia = 1.0, (1e-3, 1e-3, 1e-3)
        body.add_geom(name=f"box{i}_cube", type=mujoco.mjtGeom.mjGEOM_BOX, size=(r, r, r), priority=1)
        body.add_geom(name=f"box{i}_round", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=(r, r, 0.0), priority=1)
    for i in range(num_switch):
        base = world.add_body(name=f"switch{i}", pos=(0.0, 0.0, 0.0))
        base.add_geom(name=f"switch{i}_base", type=mujoco.mjtGeom.mjGEOM_BOX, size=BASE_SIZE,
                      pos=(0.0, 0.0, BASE_SIZE[2]), rgba=BASE_RGBA)
        lever = base.add_body(name=f"lever{i}", pos=(0.0, 0.0, 2 * BASE_SIZE[2]))
        lever.add_joint(name=f"switch{i}_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=(0, 1, 0), limited=True,
                        range=(-ANGLE_LIMIT, ANGLE_LIMIT), damping=HINGE_DAMPING, solref_limit=LIMIT_SOLREF)
        lever.explicitinertial = True
        lever.mass, lever.inertia, lever.ipos = 1.0, (1e-4, 1e-4, 1e-5), (0.0, 0.0, LEVER_LENGTH / 2)
        lever.add_geom(name=f"switch{i}_lever", type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=(LEVER_RADIUS, 0, 0),
                       fromto=(0.0, 0.0, 0.0, 0.0, 0.0, LEVER_LENGTH), rgba=BASE_RGBA)
        spec.add_exclude(bodyname1=f"switch{i}", bodyname2=f"lever{i}")  # the base is static: not parent-filtered
        head = (0.0, 0.0, LEVER_LENGTH)
        lever.add_geom(name=f"switch{i}_cube", type=mujoco.mjtGeom.mjGEOM_BOX, size=(HEAD_SIZE,) * 3, pos=head)
        lever.add_geom(name=f"switch{i}_round", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=(HEAD_SIZE, 0, 0), pos=head)
    return spec.compile()


def _add_effector(spec: mujoco.MjSpec) -> None:
    """The end effector: slides x, y, z with position servos, and two fingers on y slides with their own servos."""
    body = spec.worldbody.add_body(name="effector", pos=(0.0, 0.0, 0.0), gravcomp=1.0)
    limits = {"x": (-TABLE_HALF, TABLE_HALF), "y": (-TABLE_HALF, TABLE_HALF), "z": EFFECTOR_Z}
    for axis, name, force in zip(((1, 0, 0), (0, 1, 0), (0, 0, 1)), "xyz", SERVO_FORCE, strict=True):
        body.add_joint(name=f"effector_{name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, limited=True,
                       range=limits[name])
        _servo(spec, f"effector_{name}", SERVO_KP, SERVO_KV, force, limits[name])
    body.add_geom(name="palm", type=mujoco.mjtGeom.mjGEOM_BOX, size=PALM_SIZE,
                  pos=(0.0, 0.0, 2 * FINGER_SIZE[2] + PALM_SIZE[2]), mass=EFFECTOR_MASS / 3, rgba=EFFECTOR_RGBA,
                  priority=2)
    for side, sign in (("left", -1.0), ("right", 1.0)):
        finger = body.add_body(name=f"finger_{side}", pos=(0.0, 0.0, 0.0), gravcomp=1.0)
        finger.add_joint(name=f"finger_{side}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(0, sign, 0), limited=True,
                         range=(0.0, GAP_MAX / 2))
        _servo(spec, f"finger_{side}", FINGER_KP, 2 * np.sqrt(FINGER_KP * EFFECTOR_MASS / 3), FINGER_FORCE,
               (0.0, GAP_MAX / 2))
        finger.add_geom(name=f"finger_{side}", type=mujoco.mjtGeom.mjGEOM_BOX, size=FINGER_SIZE,
                        pos=(0.0, sign * FINGER_SIZE[1], FINGER_SIZE[2]), mass=EFFECTOR_MASS / 3,
                        rgba=EFFECTOR_RGBA, priority=2)


def _servo(spec: mujoco.MjSpec, joint: str, kp: float, kv: float, force: float, ctrl: tuple[float, float]) -> None:
    actuator = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    actuator.set_to_position(kp=kp, kv=kv)
    actuator.ctrllimited, actuator.ctrlrange = True, ctrl
    actuator.forcelimited, actuator.forcerange = True, (-force, force)


def scene_ids(model: mujoco.MjModel, num_push: int, num_switch: int) -> SceneIds:
    """Look up the ids of the effector, boxes and switches by name."""
    obj = mujoco.mjtObj

    def jid(name: str) -> int:
        return mujoco.mj_name2id(model, obj.mjOBJ_JOINT, name)

    def gid(name: str) -> int:
        return mujoco.mj_name2id(model, obj.mjOBJ_GEOM, name)

    def bid(name: str) -> int:
        return mujoco.mj_name2id(model, obj.mjOBJ_BODY, name)

    box_geoms = np.array([[gid(f"box{i}_{s}") for s in SHAPE_NAMES] for i in range(num_push)], int).reshape(-1, 2)
    head_geoms = np.array([[gid(f"switch{i}_{s}") for s in SHAPE_NAMES] for i in range(num_switch)], int).reshape(-1, 2)
    hinge = np.array([jid(f"switch{i}_hinge") for i in range(num_switch)], int)
    box_joint = np.array([jid(f"box{i}_x") for i in range(num_push)], int)
    effector = [jid(f"effector_{a}") for a in "xyz"]
    geom_object = np.full(model.ngeom, -1)
    geom_object[[gid("palm"), gid("finger_left"), gid("finger_right")]] = 0
    for i, row in enumerate(box_geoms):
        geom_object[row] = 1 + i
    for i in range(num_switch):
        geom_object[[gid(f"switch{i}_base"), gid(f"switch{i}_lever"), *head_geoms[i]]] = 1 + num_push + i
    return SceneIds(
        effector_body=bid("effector"),
        effector_qpos=model.jnt_qposadr[effector].copy(), effector_qvel=model.jnt_dofadr[effector].copy(),
        finger_qpos=model.jnt_qposadr[[jid("finger_left"), jid("finger_right")]].copy(),
        box_body=np.array([bid(f"box{i}") for i in range(num_push)], int),
        box_geoms=box_geoms, box_qpos=model.jnt_qposadr[box_joint].copy(), box_qvel=model.jnt_dofadr[box_joint].copy(),
        base_body=np.array([bid(f"switch{i}") for i in range(num_switch)], int),
        lever_body=np.array([bid(f"lever{i}") for i in range(num_switch)], int),
        head_geoms=head_geoms, hinge=hinge, hinge_qpos=model.jnt_qposadr[hinge].copy(),
        hinge_qvel=model.jnt_dofadr[hinge].copy(), geom_object=geom_object,
        camera=mujoco.mj_name2id(model, obj.mjOBJ_CAMERA, CAMERA_NAME))


def _switch_on(model: mujoco.MjModel, geoms: np.ndarray, shape: int, colour: int) -> None:
    """Make ``geoms[shape]`` the collision and drawn shape of an object, in ``colour``; hide the other."""
    on, off = geoms[shape], geoms[1 - shape]
    model.geom_contype[on] = model.geom_conaffinity[on] = 1
    model.geom_contype[off] = model.geom_conaffinity[off] = 0
    model.geom_group[on], model.geom_group[off] = 0, 3
    model.geom_rgba[on] = (*PALETTE[COLOUR_NAMES[colour]], 1.0)
    model.geom_rgba[off] = (0.0, 0.0, 0.0, 0.0)


def configure_objects(model: mujoco.MjModel, data: mujoco.MjData, ids: SceneIds, shapes: np.ndarray,
                      colours: np.ndarray, masses: np.ndarray, frictions: np.ndarray, bases: np.ndarray) -> None:
    """Give the boxes then the switches (rows of ``shapes``, ``colours``, ``masses``, ``frictions``, in the
    paper's units) their look and physics; ``bases`` (S, 2) m are the switch positions. Refreshes the constants."""
    num_push = len(ids.box_body)
    for i, body in enumerate(ids.box_body):
        _switch_on(model, ids.box_geoms[i], shapes[i], colours[i])
        mass = masses[i] * BOX_MASS_UNIT
        model.body_mass[body] = mass
        r = BOX_SIZE / 2
        model.body_inertia[body] = np.full(3, mass * BOX_SIZE**2 / 6) if shapes[i] == 0 else np.full(3, mass * r**2 / 2)
        model.geom_friction[ids.box_geoms[i], 0] = frictions[i]
    for j, body in enumerate(ids.lever_body):
        k = num_push + j
        _switch_on(model, ids.head_geoms[j], shapes[k], colours[k])
        mass = masses[k] * LEVER_MASS_UNIT
        model.body_mass[body] = mass
        side = mass * LEVER_LENGTH**2 / 3  # a rod about its hinge end, shifted to its centre below
        model.body_inertia[body] = (side / 4, side / 4, 1e-6)
        model.dof_frictionloss[model.jnt_dofadr[ids.hinge[j]]] = frictions[k] * HINGE_FRICTION_UNIT
        model.body_pos[ids.base_body[j], :2] = bases[j]
    mujoco.mj_setConst(model, data)


def to_table_frame(pos: np.ndarray) -> np.ndarray:
    """World positions (..., 3) m -> table frame (x / TABLE_HALF, y / TABLE_HALF, z / BOX_SIZE)."""
    return pos / np.array([TABLE_HALF, TABLE_HALF, BOX_SIZE])


def from_table_frame(pos: np.ndarray) -> np.ndarray:
    """Inverse of ``to_table_frame``."""
    return pos * np.array([TABLE_HALF, TABLE_HALF, BOX_SIZE])
