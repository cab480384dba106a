"""Compose the MuJoCo model of a task: hand file + fingertips on flexures + object on its environment joint.

The hand file (task.hand.model_file) holds only the hand; this module adds, with MjSpec:

* per finger, a fingertip body ``<finger>_tip`` under the anchor body at the flexure rest frame T_af0,
  with 3 slide + 3 hinge joints (zero = rest), the dome (a sphere of the fingertip radius) and the
  flexure damping D = damping_s·K as joint damping (diagonal K) or fixed tendons along K's
  eigenvectors (coupled K), implicitly integrated. The flexure *stiffness* is not a MuJoCo spring:
  :mod:`sim.flexure` applies the exact law each step.
* the object (cylinder, sphere, ellipsoid, or box with rounded edges) with its environment joint:
  ``hinge`` (axial support), ``screw`` (hinge and slide coupled by a joint equality, hinge = slide/pitch),
  ``prismatic`` or ``free``.
* a position servo per hand joint: τ = kp(q_des − q) + kd(dq_des − dq), realised as a MuJoCo position
  actuator with ``kv = kd`` driven at ctrl = q_des + (kd/kp)·dq_des (identical law); gravity
  compensation of the hand's links with ``gravcomp`` (the fingertips are carried by their flexures).
* contact settings: condim 3 (rolling and spinning free, sliding resisted), elliptic cones, high
  impratio, stiff solref on the dome and object geoms.

:class:`SceneIndex` holds every id and address the plant needs, computed once.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from qproll.task.model import TIP_HINGE_ARMATURE
from qproll.task.schema import TaskConfig

__all__ = ["SceneIndex", "build_model", "build_spec", "object_inertia"]

# Contact-solver settings shared by the dome and the object (docs/sim.md §Contacts).
IMPRATIO = 1000.0
# Collision bits: hand and dome geoms (contype 2) touch only the object (conaffinity 2).
_HAND_BIT, _OBJECT_BIT = 2, 1


@dataclass(frozen=True)
class SceneIndex:
    """Ids and addresses of a composed model (all arrays read-only, indexed by finger where per-finger).

    Attributes:
        finger_names: names of the fingers, in task order.
        joint_names: actuated hand joints, in the hand model's order (the order of ``q``).
        hand_qpos_adr, hand_dof_adr: addresses of the hand joints in qpos / qvel.
        joint_range: (nh, 2) position limits [rad or m].
        actuator_id: position servo of each hand joint.
        kp, kd: servo gains [N·m/rad, N·m·s/rad].
        hand_root_body: body id of the hand's root.
        anchor_body, tip_body, dome_geom: per finger.
        flex_qpos_adr, flex_dof_adr: first of the 6 flexure coordinates (s₁ s₂ s₃ a b c) of each finger.
        T_af0: (n, 4, 4) flexure rest frames in the anchor frames.
        K: (n, 6, 6) flexure stiffnesses in {f0}; D: (n, 6, 6) damping matrices.
        radius: (n,) dome radii [m]; tip_mass: (n,) [kg].
        object_body: body id of the object; object_geoms: its geom ids.
        env_type: ``hinge``, ``screw``, ``prismatic`` or ``free``.
        object_qpos_adr, object_dof_adr: addresses of the object joint(s).
        env_axis, env_point: joint axis and a point on it, world frame.
        screw_hinge_dof, screw_slide_dof: the screw's two dofs (−1 otherwise).
        geom_finger: (ngeom,) finger whose dome a geom is, −1 otherwise.
        geom_is_object: (ngeom,) true for the object's geoms.
        preload_n: axial preload pushing the object along −axis [N].
    """

    finger_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    hand_qpos_adr: np.ndarray
    hand_dof_adr: np.ndarray
    joint_range: np.ndarray
    actuator_id: np.ndarray
    kp: float
    kd: float
    hand_root_body: int
    anchor_body: np.ndarray
    tip_body: np.ndarray
    dome_geom: np.ndarray
    flex_qpos_adr: np.ndarray
    flex_dof_adr: np.ndarray
    T_af0: np.ndarray
    K: np.ndarray
    D: np.ndarray
    radius: np.ndarray
    tip_mass: np.ndarray
    object_body: int
    object_geoms: np.ndarray
    env_type: str
    object_qpos_adr: np.ndarray
    object_dof_adr: np.ndarray
    env_axis: np.ndarray
    env_point: np.ndarray
    screw_hinge_dof: int
    screw_slide_dof: int
    geom_finger: np.ndarray
    geom_is_object: np.ndarray
    preload_n: float

    @property
    def n_fingers(self) -> int:
        return len(self.finger_names)


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    return q


def _pose_of(pos, quat) -> np.ndarray:
    T = np.eye(4)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = pos
    return T


def object_inertia(task: TaskConfig) -> np.ndarray:
    """Principal moments of a solid of the task's shape and mass about its centre [kg·m²]."""
    shape, m = task.object.shape, task.object.mass_kg
    if shape.type == "cylinder":
        R, h = shape.radius_m, shape.half_length_m
        ixx = m * (3 * R * R + 4 * h * h) / 12.0
        return np.array([ixx, ixx, 0.5 * m * R * R])
    if shape.type == "sphere":
        return np.full(3, 0.4 * m * shape.radius_m**2)
    a = np.array(shape.semi_axes_m if shape.type == "ellipsoid" else shape.half_sizes_m)
    k = 0.2 if shape.type == "ellipsoid" else 1.0 / 3.0
    return k * m * np.array([a[1] ** 2 + a[2] ** 2, a[0] ** 2 + a[2] ** 2, a[0] ** 2 + a[1] ** 2])


def _add_object_geoms(body: mujoco.MjsBody, task: TaskConfig, solref: list[float]) -> None:
    shape = task.object.shape
    common = dict(
        contype=_OBJECT_BIT,
        conaffinity=_HAND_BIT,
        condim=3,
        friction=[task.object.friction, 0.0, 0.0],
        solref=solref,
        rgba=[0.85, 0.6, 0.2, 1.0],
        density=0.0,
    )
    G = mujoco.mjtGeom
    if shape.type == "cylinder":
        body.add_geom(
            name="object", type=G.mjGEOM_CYLINDER, size=[shape.radius_m, shape.half_length_m, 0], **common
        )
    elif shape.type == "sphere":
        body.add_geom(name="object", type=G.mjGEOM_SPHERE, size=[shape.radius_m, 0, 0], **common)
    elif shape.type == "ellipsoid":
        body.add_geom(name="object", type=G.mjGEOM_ELLIPSOID, size=list(shape.semi_axes_m), **common)
    else:
        # A box with rounded edges is the Minkowski sum of a box and a ball: three slabs plus 12 edge
        # capsules (whose caps are the corner balls).
        h, r = np.array(shape.half_sizes_m), shape.edge_radius_m
        if np.any(h <= r):
            raise ValueError("box half sizes must exceed edge_radius_m")
        c = h - r
        for k in range(3):
            size = c.copy()
            size[k] = h[k]
            body.add_geom(name=f"object_slab{k}", type=G.mjGEOM_BOX, size=size.tolist(), **common)
        for k in range(3):
            i, j = [(1, 2), (0, 2), (0, 1)][k]
            for si in (-1, 1):
                for sj in (-1, 1):
                    a, b = np.zeros(3), np.zeros(3)
                    a[k], b[k] = -c[k], c[k]
                    a[i] = b[i] = si * c[i]
                    a[j] = b[j] = sj * c[j]
                    body.add_geom(
                        name=f"object_edge{k}{si > 0:d}{sj > 0:d}",
                        type=G.mjGEOM_CAPSULE,
                        size=[r, 0, 0],
                        fromto=[*a, *b],
                        **common,
                    )


def _add_object(spec: mujoco.MjSpec, task: TaskConfig, solref: list[float]) -> None:
    obj, env = task.object, task.object.environment
    T_wo = obj.pose.matrix()
    body = spec.worldbody.add_body(name="object", pos=T_wo[:3, 3].tolist(), quat=_quat(T_wo[:3, :3]).tolist())
    body.explicitinertial = True
    body.mass = obj.mass_kg
    body.ipos = list(obj.com_m)
    body.inertia = object_inertia(task).tolist()
    _add_object_geoms(body, task, solref)
    # The joint axis and point are given in {w}; MuJoCo wants them in the body frame.
    R = T_wo[:3, :3]
    axis_b = (R.T @ np.array(env.axis)).tolist()
    pos_b = (R.T @ (np.array(env.point_m) - T_wo[:3, 3])).tolist()
    J = mujoco.mjtJoint
    if env.type == "free":
        body.add_freejoint(name="object_free")
        # A floor 0.2 m below, touching only the object: a dropped object comes to rest instead of
        # falling forever (the hand's geoms and domes do not collide with it).
        spec.worldbody.add_geom(
            name="floor",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[0.5, 0.5, 0.01],
            pos=[0.0, 0.0, float(T_wo[2, 3]) - 0.2],
            contype=_HAND_BIT,
            conaffinity=_OBJECT_BIT,
            rgba=[0.3, 0.35, 0.4, 1.0],
        )
        return

    def add_joint(name: str, kind: mujoco.mjtJoint, resisted: bool) -> None:
        """One object joint on the environment's axis; ``resisted``: with its friction and damping."""
        body.add_joint(
            name=name,
            type=kind,
            axis=axis_b,
            pos=pos_b,
            frictionloss=env.friction_loss if resisted else 0.0,
            damping=env.damping if resisted else 0.0,
        )

    # A screw has one degree of freedom (the thread below couples its slide to its hinge): its friction
    # and damping act on the hinge only.
    if env.type in ("hinge", "screw"):
        add_joint("object_hinge", J.mjJNT_HINGE, resisted=True)
    if env.type in ("prismatic", "screw"):
        add_joint("object_slide", J.mjJNT_SLIDE, resisted=env.type == "prismatic")
    if env.type == "screw":
        # hinge = slide / pitch. This orientation of the coupling is the stiff one (stack-notes).
        spec.add_equality(
            name="object_thread",
            type=mujoco.mjtEq.mjEQ_JOINT,
            name1="object_hinge",
            name2="object_slide",
            data=[0.0, 1.0 / env.pitch_m_per_rad, 0.0, 0.0, 0.0, *[0.0] * 7],
        )


def _add_fingertip(spec: mujoco.MjSpec, task: TaskConfig, i: int, solref: list[float]) -> None:
    fc = task.hand.fingers[i]
    anchor = spec.body(fc.anchor_body)
    if anchor is None:
        raise ValueError(f"finger {fc.name!r}: anchor body {fc.anchor_body!r} is not in {task.model_path()}")
    T = fc.T_af0.matrix()
    tip = anchor.add_body(name=f"{fc.name}_tip", pos=T[:3, 3].tolist(), quat=_quat(T[:3, :3]).tolist())
    r, m = fc.fingertip.radius_m, fc.fingertip.mass_kg
    tip.explicitinertial = True
    tip.mass = m
    tip.ipos = [0.0, 0.0, 0.0]
    tip.inertia = [0.4 * m * r * r] * 3
    tip.gravcomp = 0.0
    J = mujoco.mjtJoint
    # Every joint attribute is set explicitly: the hand's default classes must not leak into the flexure.
    for k in range(6):
        slide = k < 3
        tip.add_joint(
            name=f"{fc.name}_flex_{'s' if slide else 'r'}{k % 3}",
            type=J.mjJNT_SLIDE if slide else J.mjJNT_HINGE,
            axis=np.eye(3)[k % 3].tolist(),
            pos=[0.0, 0.0, 0.0],
            limited=0,
            armature=0.0 if slide else TIP_HINGE_ARMATURE,
            damping=0.0,
            stiffness=0.0,
            frictionloss=0.0,
            springref=0.0,
        )
    tip.add_geom(
        name=f"{fc.name}_dome",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[r, 0, 0],
        contype=_HAND_BIT,
        conaffinity=0,
        condim=3,
        friction=[fc.fingertip.friction, 0.0, 0.0],
        solref=solref,
        density=0.0,
        rgba=[0.2, 0.5, 0.9, 0.8],
    )
    # Flexure damping D = damping_s·K on the joint rates, ordered like K's coordinates (ω, v): hinges
    # first, then slides (the joints themselves are slides first). A diagonal K needs only joint damping;
    # a coupled K gets one fixed tendon per eigenvector (tendons double the cost of mj_step).
    K = fc.flexure.stiffness.K()
    names = [f"{fc.name}_flex_r{k}" for k in range(3)] + [f"{fc.name}_flex_s{k}" for k in range(3)]
    c = fc.flexure.damping_s
    if c == 0.0:
        return
    if not np.any(K - np.diag(np.diag(K))):
        for j, name in enumerate(names):
            spec.joint(name).damping = [
                c * K[j, j],
                0.0,
                0.0,
            ]  # MuJoCo 4 keeps 3 coefficients; the first is linear
        return
    lam, V = np.linalg.eigh(K)
    for k in range(6):
        t = spec.add_tendon(name=f"{fc.name}_flex_d{k}", damping=c * lam[k])
        for j in range(6):
            t.wrap_joint(names[j], float(V[j, k]))


def build_spec(task: TaskConfig) -> mujoco.MjSpec:
    """The MjSpec of the composed scene (see the module docstring)."""
    spec = mujoco.MjSpec.from_file(str(task.model_path()))
    simc = task.plant.sim
    spec.option.timestep = simc.timestep_s
    spec.option.integrator = {
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
        "RK4": mujoco.mjtIntegrator.mjINT_RK4,
        "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    }[simc.integrator]
    spec.option.solver = {
        "PGS": mujoco.mjtSolver.mjSOL_PGS,
        "Newton": mujoco.mjtSolver.mjSOL_NEWTON,
        "CG": mujoco.mjtSolver.mjSOL_CG,
    }[simc.solver]
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    solref = [simc.contact_solref_s, 1.0]

    hand_bodies = list(spec.worldbody.bodies)
    if len(hand_bodies) != 1:
        raise ValueError(
            f"{task.model_path()}: the hand file must have exactly one root body under worldbody"
        )
    root = hand_bodies[0]
    T_base = task.hand.base_pose.matrix() @ _pose_of(root.pos, root.quat)
    root.pos = T_base[:3, 3].tolist()
    root.quat = _quat(T_base[:3, :3]).tolist()
    if task.hand.servo.gravity_compensation:
        for b in spec.bodies:
            if b.name != "world":
                b.gravcomp = 1.0
    hand_joints = [j.name for j in spec.joints]
    servo = task.hand.servo
    for jn in hand_joints:
        act = spec.add_actuator(name=f"{jn}_servo", target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=servo.kp_nm_per_rad, kv=servo.kd_nms_per_rad)
        act.ctrllimited = 0
    for i in range(len(task.hand.fingers)):
        _add_fingertip(spec, task, i, solref)
    _add_object(spec, task, solref)
    # For pictures only: a light, and the support shaft of a hinge or screw (no collision).
    spec.worldbody.add_light(pos=[0.0, -0.3, 0.5], dir=[0.0, 0.6, -1.0], diffuse=[0.7, 0.7, 0.7])
    env = task.object.environment
    if env.type in ("hinge", "screw"):
        a, p = np.array(env.axis), np.array(env.point_m)
        spec.worldbody.add_geom(
            name="support",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[*(p - 0.2 * a), *(p - 0.05 * a)],
            size=[0.004, 0, 0],
            contype=0,
            conaffinity=0,
            group=2,
            rgba=[0.5, 0.5, 0.5, 1.0],
        )
    return spec


def build_model(task: TaskConfig, flexure_plugin: bool = False) -> tuple[mujoco.MjModel, SceneIndex]:
    """Compile the task's scene and index it.

    With ``flexure_plugin`` the fingertips carry the ``qproll.flexure`` engine plugin
    (:mod:`sim.flexure_plugin`, which must be loaded): the flexure law then acts inside ``mj_step``.
    Without it the scene has no flexure stiffness and the caller applies the law (:mod:`sim.flexure`).
    """
    spec = build_spec(task)
    hand_joint_names = tuple(a.target for a in spec.actuators)
    if flexure_plugin:
        from sim import flexure_plugin as fp

        fp.attach_flexure_plugin(spec, [f"{f.name}_tip" for f in task.hand.fingers])
    model = spec.compile()
    index = _index(model, task, hand_joint_names)
    if flexure_plugin:
        fp.set_flexure_parameters(model, index.tip_body, index.K, index.object_body)
    return model, index


def _ro(a) -> np.ndarray:
    a = np.array(a)
    a.flags.writeable = False
    return a


def _index(m: mujoco.MjModel, task: TaskConfig, joint_names: tuple[str, ...]) -> SceneIndex:
    def jid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)

    def bid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)

    def gid(name: str) -> int:
        return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)

    fingers = task.hand.fingers
    hj = [jid(n) for n in joint_names]
    env = task.object.environment
    obj = bid("object")
    obj_joints = [j for j in range(m.njnt) if m.jnt_bodyid[j] == obj]
    obj_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == obj]
    geom_finger = np.full(m.ngeom, -1, dtype=np.intp)
    for i, f in enumerate(fingers):
        geom_finger[gid(f"{f.name}_dome")] = i
    geom_is_object = np.zeros(m.ngeom, dtype=bool)
    geom_is_object[obj_geoms] = True
    Ks = np.array([f.flexure.stiffness.K() for f in fingers])
    screw_h = screw_s = -1
    if env.type == "screw":
        screw_h = int(m.jnt_dofadr[jid("object_hinge")])
        screw_s = int(m.jnt_dofadr[jid("object_slide")])
    return SceneIndex(
        finger_names=tuple(f.name for f in fingers),
        joint_names=joint_names,
        hand_qpos_adr=_ro(m.jnt_qposadr[hj]),
        hand_dof_adr=_ro(m.jnt_dofadr[hj]),
        joint_range=_ro(m.jnt_range[hj]),
        actuator_id=_ro(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{n}_servo") for n in joint_names]
        ),
        kp=task.hand.servo.kp_nm_per_rad,
        kd=task.hand.servo.kd_nms_per_rad,
        hand_root_body=int(m.body_rootid[bid(fingers[0].anchor_body)]),
        anchor_body=_ro([bid(f.anchor_body) for f in fingers]),
        tip_body=_ro([bid(f"{f.name}_tip") for f in fingers]),
        dome_geom=_ro([gid(f"{f.name}_dome") for f in fingers]),
        flex_qpos_adr=_ro([m.jnt_qposadr[jid(f"{f.name}_flex_s0")] for f in fingers]),
        flex_dof_adr=_ro([m.jnt_dofadr[jid(f"{f.name}_flex_s0")] for f in fingers]),
        T_af0=_ro([f.T_af0.matrix() for f in fingers]),
        K=_ro(Ks),
        D=_ro([f.flexure.damping_s * f.flexure.stiffness.K() for f in fingers]),
        radius=_ro([f.fingertip.radius_m for f in fingers]),
        tip_mass=_ro([f.fingertip.mass_kg for f in fingers]),
        object_body=obj,
        object_geoms=_ro(obj_geoms),
        env_type=env.type,
        object_qpos_adr=_ro([m.jnt_qposadr[j] for j in obj_joints]),
        object_dof_adr=_ro([m.jnt_dofadr[j] for j in obj_joints]),
        env_axis=_ro(env.axis),
        env_point=_ro(env.point_m),
        screw_hinge_dof=screw_h,
        screw_slide_dof=screw_s,
        geom_finger=_ro(geom_finger),
        geom_is_object=_ro(geom_is_object),
        preload_n=env.preload_n,
    )
