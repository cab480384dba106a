"""Hand kinematics: anchor and flexure rest-frame poses and spatial anchor Jacobians from joint angles.

The hand is loaded with Pinocchio from the same model file (MJCF or URDF) the simulator uses. Every joint of
the model is a hand joint (an arm or wrist in front of the palm included), so an anchor twist is

.. math::  V_{a_i} = J_i(θ)\\, \\dot θ,\\qquad J_i ∈ ℝ^{6×n_q}

in Modern Robotics ordering V = (ω, v), spatial: v is the velocity of the anchor-body point that is at the
world origin (mechanics.md §1). Pinocchio's ``WORLD`` frame Jacobian is that same spatial velocity ordered
(v, ω), so only its halves are swapped. (Its ``LOCAL_WORLD_ALIGNED`` Jacobian would give the velocity of the
frame origin instead, which differs by p × ω.)

Per tick, :meth:`HandKinematics.update` runs one compiled function of the joint angles
(:mod:`qproll.control.kinematics_sx`, the same kinematics generated as C from the Pinocchio model) that
writes T_wa, J and T_wf0 in place; without a C compiler (or for a joint that is neither a hinge nor a
slide) it calls Pinocchio, and :attr:`HandKinematics.kinematics_note` says why.

MJCF caveat: Pinocchio reads only the first body under ``<worldbody>``; the hand must have one root body.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from qproll._codegen_cache import bind_buffer
from qproll.control.finite import all_finite
from qproll.control.kinematics_sx import compiled_kinematics
from qproll.mechanics.errors import InvalidInputError, require_pose, require_shape

__all__ = ["HandKinematics"]


def _load_model(path: Path) -> pin.Model:
    suffix = path.suffix.lower()
    if suffix == ".urdf":
        return pin.buildModelFromUrdf(str(path))
    if suffix in (".xml", ".mjcf"):
        return pin.buildModelFromMJCF(str(path))
    raise InvalidInputError(f"hand model {path} is neither MJCF (.xml) nor URDF (.urdf)")


class HandKinematics:
    """Forward kinematics of a hand with one anchor body per finger.

    Args:
        model_path: MJCF or URDF file of the hand.
        anchor_bodies: name of each finger's anchor body (the link that carries the flexure).
        T_af0: per finger, the flexure rest frame {f0} in the anchor frame (4×4) [m].
        T_w_base: pose of the model's world frame in the task world {w} (the hand's base pose) [m].
        joint_names: order of ``q`` used by the caller (e.g. the plant's); default: the model's order.
            Must name every joint of the model exactly once.
        backend: ``"auto"`` (compiled where a C compiler works, else Pinocchio), ``"compiled"`` or
            ``"pinocchio"`` (the reference).

    After :meth:`update`, :attr:`T_wa`, :attr:`T_wf0` (n×4×4) and :attr:`J` (6n×n_q, finger i in rows
    6i…6i+5) hold the current values. The arrays are overwritten in place by each update.
    """

    def __init__(
        self,
        model_path: str | Path,
        anchor_bodies: Sequence[str],
        T_af0: Sequence[np.ndarray] | None = None,
        T_w_base: np.ndarray | None = None,
        joint_names: Sequence[str] | None = None,
        backend: str = "auto",
    ):
        if backend not in ("auto", "compiled", "pinocchio"):
            raise InvalidInputError(
                f"kinematics backend must be auto, compiled or pinocchio, got {backend!r}"
            )
        path = Path(model_path)
        if not path.is_file():
            raise InvalidInputError(f"hand model file not found: {path}")
        self.model = _load_model(path)
        self.data = self.model.createData()
        if self.model.nq != self.model.nv:
            raise InvalidInputError(
                f"{path}: only 1-dof joints (hinge, slide) are supported; nq = {self.model.nq}, "
                f"nv = {self.model.nv}"
            )
        model_joints = tuple(self.model.names[1:])
        if any(self.model.joints[j].nq != 1 for j in range(1, self.model.njoints)):
            raise InvalidInputError(f"{path}: every joint must have one degree of freedom")
        if joint_names is None:
            joint_names = model_joints
        if sorted(joint_names) != sorted(model_joints):
            raise InvalidInputError(
                f"joint_names {list(joint_names)} are not a permutation of the model's joints "
                f"{list(model_joints)}"
            )
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.nq = len(self.joint_names)
        # caller index k ↔ model index perm[k]
        self._perm = np.array(
            [self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names], dtype=np.intp
        )
        self._identity_order = bool(np.all(self._perm == np.arange(self.nq)))
        self._q_model = np.zeros(self.nq)

        self.n_fingers = len(anchor_bodies)
        if self.n_fingers == 0:
            raise InvalidInputError("at least one anchor body is needed")
        self._frame_ids = []
        for name in anchor_bodies:
            if not self.model.existFrame(name, pin.FrameType.BODY):
                bodies = [f.name for f in self.model.frames if f.type == pin.FrameType.BODY]
                raise InvalidInputError(f"anchor body {name!r} is not in {path} (bodies: {bodies})")
            self._frame_ids.append(self.model.getFrameId(name, pin.FrameType.BODY))
        self.anchor_bodies = tuple(anchor_bodies)

        if T_af0 is None:
            T_af0 = [np.eye(4)] * self.n_fingers
        if len(T_af0) != self.n_fingers:
            raise InvalidInputError(f"{len(T_af0)} T_af0 poses for {self.n_fingers} fingers")
        self.T_af0 = np.array([require_pose(T, "T_af0", i) for i, T in enumerate(T_af0)])
        self.T_af0.flags.writeable = False
        self.T_w_base = np.eye(4) if T_w_base is None else require_pose(T_w_base, "T_w_base").copy()
        self.T_w_base.flags.writeable = False
        # The base pose goes into the model itself (placements of everything attached to the universe),
        # so Pinocchio's poses and Jacobians are already in {w}.
        base = pin.SE3(self.T_w_base[:3, :3].copy(), self.T_w_base[:3, 3].copy())
        for j in range(1, self.model.njoints):
            if self.model.parents[j] == 0:
                self.model.jointPlacements[j] = base * self.model.jointPlacements[j]
        for k in range(1, len(self.model.frames)):
            frame = self.model.frames[k]
            if frame.parentJoint == 0:
                frame.placement = base * frame.placement
                self.model.frames[k] = frame
        self.data = self.model.createData()

        lo = self.model.lowerPositionLimit[self._perm].copy()
        hi = self.model.upperPositionLimit[self._perm].copy()
        self.q_min, self.q_max = lo, hi
        self.q_min.flags.writeable = False
        self.q_max.flags.writeable = False

        n = self.n_fingers
        self.T_wa = np.tile(np.eye(4), (n, 1, 1))
        self.T_wf0 = np.tile(np.eye(4), (n, 1, 1))
        self.J = np.zeros((6 * n, self.nq))
        self.q = np.full(self.nq, np.nan)
        self._bound = False
        self._compiled = None
        self.kinematics_note = ""
        if backend != "pinocchio":
            self._compiled, note = compiled_kinematics(self.model, self._frame_ids, self._perm, self.T_af0)
            if self._compiled is None:
                if backend == "compiled":
                    raise InvalidInputError(f"compiled kinematics unavailable: {note}")
                self.kinematics_note = f"compiled kinematics unavailable ({note}); using Pinocchio"
        self._bind_compiled()
        self.backend = "pinocchio" if self._compiled is None else "compiled"

    @classmethod
    def from_task(cls, task, joint_names: Sequence[str] | None = None) -> HandKinematics:
        """Build from a :class:`qproll.task.schema.TaskConfig` (model file, anchors, T_af0, base pose)."""
        fingers = task.hand.fingers
        return cls(
            task.model_path(),
            [f.anchor_body for f in fingers],
            [f.T_af0.matrix() for f in fingers],
            task.hand.base_pose.matrix(),
            joint_names,
        )

    def bind(self, T_wa: np.ndarray, J: np.ndarray) -> None:
        """Write the anchor poses and the Jacobian into the caller's arrays from now on (e.g. views of a
        parameter vector, so that nothing is copied per tick). Shapes (n, 4, 4) and (6n, n_q)."""
        if self._bound:
            raise InvalidInputError("this HandKinematics already feeds a controller; give each its own")
        if T_wa.shape != self.T_wa.shape or J.shape != self.J.shape:
            raise InvalidInputError(f"bind needs arrays of shapes {self.T_wa.shape} and {self.J.shape}")
        self._bound = True
        T_wa[...] = self.T_wa
        J[...] = self.J
        self.T_wa, self.J = T_wa, J
        self._bind_compiled()

    def _bind_compiled(self) -> None:
        """Point the compiled function at q (its input) and T_wa, J, T_wf0 (its outputs)."""
        if self._compiled is not None:
            self._eval, self._keepalive = bind_buffer(
                self._compiled, (self.q,), (self.T_wa, self.J, self.T_wf0)
            )

    def position_limits(self, margin: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Joint position limits [rad or m], shrunk by ``margin`` on both sides (infinite stay infinite)."""
        return self.q_min + margin, self.q_max - margin

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics and anchor Jacobians at joint positions ``q`` (caller's joint order)."""
        if q.shape != (self.nq,) or not all_finite(q):
            require_shape(q, (self.nq,), "joint positions q")
        if self._compiled is not None:
            self.q[:] = q
            self._eval()
            return
        if self._identity_order:
            self._q_model[:] = q
        else:
            self._q_model[self._perm] = q
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, self._q_model)
        pin.updateFramePlacements(model, data)
        self.q[:] = q
        J, T_wa = self.J, self.T_wa
        world = pin.ReferenceFrame.WORLD
        for i, fid in enumerate(self._frame_ids):
            M = data.oMf[fid]
            T_wa[i, :3, :3] = M.rotation
            T_wa[i, :3, 3] = M.translation
            Jp = pin.getFrameJacobian(model, data, fid, world)
            # Pinocchio orders (v, ω); MR orders (ω, v).
            r = 6 * i
            J[r : r + 3] = Jp[3:]
            J[r + 3 : r + 6] = Jp[:3]
        if not self._identity_order:
            J[:] = J[:, self._perm]
        np.matmul(T_wa, self.T_af0, out=self.T_wf0)

    def jacobian(self, finger: int) -> np.ndarray:
        """The 6×n_q spatial Jacobian of anchor ``finger`` (a view into :attr:`J`)."""
        return self.J[6 * finger : 6 * finger + 6]
