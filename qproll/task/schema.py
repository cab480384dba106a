"""Task files: pydantic models of the task YAML, and loading with errors that point into the file.

A task names the hand (model file + per-finger fingertip/flexure parameters), the object and its
environment joint, the initial grasp, the desired motion, the controller, the loop rate, the plant and the
success criteria. Unknown keys are rejected; a field carries its unit in its name where it is not obvious.

Matrices and vectors follow Modern Robotics ordering: twists (ω, v), wrenches (m, f), and a 6×6
stiffness acts on the deflection (ω, v) and gives (m, f).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from qproll.mechanics.errors import QprollError

PositiveFloat = Annotated[float, Field(gt=0.0)]
NonNegativeFloat = Annotated[float, Field(ge=0.0)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vec6 = Annotated[list[float], Field(min_length=6, max_length=6)]


def _unit(v: list[float]) -> list[float]:
    n = math.sqrt(sum(x * x for x in v))
    if not n > 1e-9 or not math.isfinite(n):
        raise ValueError("must be a non-zero finite vector")
    return [x / n for x in v]


# A direction: any non-zero 3-vector, stored normalised.
UnitVec3 = Annotated[Vec3, AfterValidator(_unit)]


class Strict(BaseModel):
    """Base of every section: unknown keys are errors, values are validated on assignment too."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


# --------------------------------------------------------------------------------------------------
# Geometry helpers


def rpy_to_matrix(rpy: list[float] | np.ndarray) -> np.ndarray:
    """Rotation R = Rz(yaw) Ry(pitch) Rx(roll) from roll-pitch-yaw [rad] (fixed axes x, y, z)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


class PoseConfig(Strict):
    """A pose: translation [m] and roll-pitch-yaw [rad] (R = Rz Ry Rx)."""

    position_m: Vec3 = [0.0, 0.0, 0.0]
    rpy_rad: Vec3 = [0.0, 0.0, 0.0]

    def matrix(self) -> np.ndarray:
        """The 4×4 homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(self.rpy_rad)
        T[:3, 3] = self.position_m
        return T


# --------------------------------------------------------------------------------------------------
# Hand


class StiffnessConfig(Strict):
    """Flexure stiffness K_spr in the fingertip rest frame {f0}, MR ordering.

    Either the full 6×6 ``matrix`` (acting on the deflection (ω, v), giving (m, f)) or the diagonal
    ``rotational_nm_per_rad`` and ``translational_n_per_m`` with an optional 3×3 ``coupling`` block
    K_ωv [N/rad, i.e. N·m/m] (K = [[K_rr, K_c], [K_cᵀ, K_tt]]). The result must be SPD.
    """

    rotational_nm_per_rad: Vec3 | None = None
    translational_n_per_m: Vec3 | None = None
    coupling_n_per_rad: list[Vec3] | None = None
    matrix: list[Vec6] | None = None

    @model_validator(mode="after")
    def _check(self) -> StiffnessConfig:
        diag = self.rotational_nm_per_rad is not None or self.translational_n_per_m is not None
        if self.matrix is not None and (diag or self.coupling_n_per_rad is not None):
            raise ValueError("give either 'matrix' or the diagonal blocks, not both")
        if self.matrix is None and not (
            self.rotational_nm_per_rad is not None and self.translational_n_per_m is not None
        ):
            raise ValueError(
                "give 'matrix' (6×6) or both 'rotational_nm_per_rad' and 'translational_n_per_m'"
            )
        if self.matrix is not None and len(self.matrix) != 6:
            raise ValueError("'matrix' must have 6 rows of 6")
        if self.coupling_n_per_rad is not None and len(self.coupling_n_per_rad) != 3:
            raise ValueError("'coupling_n_per_rad' must be 3×3")
        K = self.K()
        if not np.all(np.isfinite(K)):
            raise ValueError("stiffness contains NaN or inf")
        if np.abs(K - K.T).max() > 1e-9 * max(np.abs(K).max(), 1.0):
            raise ValueError("stiffness matrix is not symmetric")
        w = np.linalg.eigvalsh(K)
        if w.min() <= 0.0:
            raise ValueError(f"stiffness is not positive definite (eigenvalues {np.round(w, 6).tolist()})")
        return self

    def K(self) -> np.ndarray:
        """The 6×6 stiffness [N·m/rad, N/rad; N/rad, N/m]."""
        if self.matrix is not None:
            return np.array(self.matrix, dtype=float)
        K = np.zeros((6, 6))
        K[:3, :3] = np.diag(self.rotational_nm_per_rad)
        K[3:, 3:] = np.diag(self.translational_n_per_m)
        if self.coupling_n_per_rad is not None:
            C = np.array(self.coupling_n_per_rad, dtype=float)
            K[:3, 3:] = C
            K[3:, :3] = C.T
        return K


class FingertipConfig(Strict):
    """Hemispherical dome: radius [m], dome axis in {f} and the sensing cap half-angle [rad]."""

    radius_m: PositiveFloat = 0.0127
    dome_axis: UnitVec3 = [0.0, 0.0, 1.0]
    cap_half_angle_rad: Annotated[float, Field(gt=0.0, le=math.pi / 2)] = 1.2
    mass_kg: PositiveFloat = 0.007
    friction: PositiveFloat = 1.0


class FlexureConfig(Strict):
    """The 6-dof flexure between anchor and fingertip.

    ``damping_s`` is the plant's stiffness-proportional damping time constant (D = damping_s · K [s],
    docs/sim.md); ``max_rotation_rad`` and ``max_translation_m`` bound the controller's predicted
    deflection (I6) and the grips ``qproll validate`` accepts.
    """

    stiffness: StiffnessConfig = Field(
        default_factory=lambda: StiffnessConfig(
            rotational_nm_per_rad=[0.5, 0.5, 0.5], translational_n_per_m=[600.0, 600.0, 600.0]
        )
    )
    damping_s: NonNegativeFloat = 0.01
    max_rotation_rad: PositiveFloat = 0.35
    max_translation_m: PositiveFloat = 0.006


class FingerConfig(Strict):
    """One finger: which body of the hand model is its anchor, and its fingertip and flexure."""

    name: str
    anchor_body: str
    T_af0: PoseConfig = Field(default_factory=PoseConfig)
    fingertip: FingertipConfig = Field(default_factory=FingertipConfig)
    flexure: FlexureConfig = Field(default_factory=FlexureConfig)


class ServoConfig(Strict):
    """PD position servo with gravity compensation, per joint (as in the paper)."""

    kp_nm_per_rad: PositiveFloat = 3.0
    kd_nms_per_rad: NonNegativeFloat = 0.05
    gravity_compensation: bool = True


class JointLimitsConfig(Strict):
    """Joint-rate limits used by the controller and the command smoother (positions come from the
    model file unless ``position_margin_rad`` shrinks them)."""

    max_velocity_rad_s: PositiveFloat = 2.0
    max_acceleration_rad_s2: PositiveFloat = 40.0
    max_jerk_rad_s3: PositiveFloat = 4000.0
    position_margin_rad: NonNegativeFloat = 0.02


class HandConfig(Strict):
    """The hand: a model file (MJCF or URDF, relative to the task file) and its fingers."""

    model_file: str
    fingers: list[FingerConfig] = Field(min_length=1)
    servo: ServoConfig = Field(default_factory=ServoConfig)
    joint_limits: JointLimitsConfig = Field(default_factory=JointLimitsConfig)
    base_pose: PoseConfig = Field(default_factory=PoseConfig)

    @model_validator(mode="after")
    def _names(self) -> HandConfig:
        names = [f.name for f in self.fingers]
        if len(set(names)) != len(names):
            raise ValueError(f"finger names must be unique, got {names}")
        return self


# --------------------------------------------------------------------------------------------------
# Object and environment


class CylinderShape(Strict):
    """A cylinder about the object z axis; the usable band for contacts is |z| ≤ usable_half_length_m."""

    type: Literal["cylinder"]
    radius_m: PositiveFloat
    half_length_m: PositiveFloat
    usable_half_length_m: PositiveFloat | None = None

    @model_validator(mode="after")
    def _band(self) -> CylinderShape:
        if self.usable_half_length_m is not None and self.usable_half_length_m > self.half_length_m:
            raise ValueError("usable_half_length_m exceeds half_length_m")
        return self


class SphereShape(Strict):
    type: Literal["sphere"]
    radius_m: PositiveFloat


class EllipsoidShape(Strict):
    type: Literal["ellipsoid"]
    semi_axes_m: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]


class BoxShape(Strict):
    """A box with rounded edges (half sizes, edge radius) — a free object for grasping."""

    type: Literal["box"]
    half_sizes_m: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]
    edge_radius_m: PositiveFloat = 0.005


Shape = Annotated[CylinderShape | SphereShape | EllipsoidShape | BoxShape, Field(discriminator="type")]


class EnvironmentConfig(Strict):
    """How the object is joined to the world.

    ``hinge``: the paper's axial support, about ``axis`` through ``point_m``; ``screw``: the same with
    ``pitch_m_per_rad`` (lead / 2π) of axial travel per radian; ``prismatic``: a slide along ``axis``;
    ``free``: no joint. Friction and damping act along the joint; ``preload_n`` pushes along −axis
    (into the thread for a screw).
    """

    type: Literal["free", "hinge", "screw", "prismatic"]
    axis: UnitVec3 = [0.0, 0.0, 1.0]
    point_m: Vec3 = [0.0, 0.0, 0.0]
    pitch_m_per_rad: float = 0.0
    friction_loss: NonNegativeFloat = 0.0
    damping: NonNegativeFloat = 0.0
    preload_n: NonNegativeFloat = 0.0

    @model_validator(mode="after")
    def _pitch(self) -> EnvironmentConfig:
        if self.type == "screw" and self.pitch_m_per_rad == 0.0:
            raise ValueError("a screw needs a non-zero pitch_m_per_rad")
        return self


class ObjectConfig(Strict):
    """The manipulated object: shape, inertia, initial pose in {w} and its environment joint."""

    shape: Shape
    mass_kg: PositiveFloat
    com_m: Vec3 = [0.0, 0.0, 0.0]
    pose: PoseConfig = Field(default_factory=PoseConfig)
    environment: EnvironmentConfig
    friction: PositiveFloat = 1.0


# --------------------------------------------------------------------------------------------------
# Initial grasp and motion


class GraspContactConfig(Strict):
    """Where a finger should touch the object at the start, in object coordinates.

    ``azimuth_rad`` about the object z axis and ``height_m`` along it (cylinders), or ``direction`` (a
    unit vector from the object centre, for other shapes).
    """

    finger: str
    azimuth_rad: float | None = None
    height_m: float = 0.0
    direction: Vec3 | None = None


class InitialGraspConfig(Strict):
    """Joint angles [rad] in the model's joint order, or contact targets solved by inverse kinematics;
    ``grip_force_n`` is the target normal force per contact."""

    joint_angles_rad: list[float] | None = None
    contacts: list[GraspContactConfig] | None = None
    grip_force_n: PositiveFloat = 1.5
    settle_s: PositiveFloat = 0.3

    @model_validator(mode="after")
    def _one(self) -> InitialGraspConfig:
        if (self.joint_angles_rad is None) == (self.contacts is None):
            raise ValueError("give exactly one of 'joint_angles_rad' and 'contacts'")
        return self


class WaypointConfig(Strict):
    """Object pose at time ``t_s``, relative to the initial pose: a rotation vector [rad] (world axes)
    and a translation [m]; or, for an object on a hinge or screw, the joint angle ``angle_rad``."""

    t_s: NonNegativeFloat
    angle_rad: float | None = None
    rotation_rad: Vec3 | None = None
    translation_m: Vec3 = [0.0, 0.0, 0.0]


class TwistSegmentConfig(Strict):
    """A constant object twist (ω [rad/s], v [m/s], world) held for ``duration_s``."""

    duration_s: PositiveFloat
    twist: Vec6


class WrenchGoalConfig(Strict):
    """Desired wrench the object applies to its environment (−F_ext), tracked along ``axis``.

    ``target_n`` is the force along the environment axis (e.g. the axial push into a screw thread);
    ``rate_n_per_s`` is a feedforward rate. Only the along-axis component is tracked.
    """

    target_n: float = 0.0
    rate_n_per_s: float = 0.0


class MotionConfig(Strict):
    """The desired object trajectory: waypoints (piecewise-geodesic on SE(3) with minimum-jerk timing)
    or a twist profile; and the desired environment wrench."""

    waypoints: list[WaypointConfig] | None = None
    twist_profile: list[TwistSegmentConfig] | None = None
    wrench: WrenchGoalConfig = Field(default_factory=WrenchGoalConfig)

    @model_validator(mode="after")
    def _one(self) -> MotionConfig:
        if (self.waypoints is None) == (self.twist_profile is None):
            raise ValueError("give exactly one of 'waypoints' and 'twist_profile'")
        if self.waypoints is not None:
            ts = [w.t_s for w in self.waypoints]
            if ts != sorted(ts) or len(set(ts)) != len(ts):
                raise ValueError("waypoint times must be strictly increasing")
        return self

    def duration_s(self) -> float:
        """Length of the motion [s]."""
        if self.waypoints is not None:
            return self.waypoints[-1].t_s
        return sum(s.duration_s for s in self.twist_profile or [])


# --------------------------------------------------------------------------------------------------
# Controller


class WeightsConfig(Strict):
    """Objective weights of the per-tick QP (dimensionless, relative)."""

    object_twist: PositiveFloat = 1.0
    wrench_rate: NonNegativeFloat = 1e-3
    joint_rate: PositiveFloat = 1e-5
    grip_force: NonNegativeFloat = 1e-3
    contact_centring: NonNegativeFloat = 1e-4


class GainsConfig(Strict):
    """Feedback gains [1/s]: object pose (vision), wrench, grip force and contact location (tactile)."""

    pose_kp_per_s: NonNegativeFloat = 4.0
    wrench_k_per_s: NonNegativeFloat = 5.0
    grip_force_k_per_s: NonNegativeFloat = 5.0
    centring_k_per_s: NonNegativeFloat = 0.5


class FrictionConfig(Strict):
    """Friction pyramid used by the controller: coefficient, facet count, and margin (the pyramid is
    shrunk to (1 − margin) μ)."""

    mu: PositiveFloat = 0.8
    facets: Annotated[int, Field(ge=3, le=32)] = 8
    margin: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.25


class NormalForceConfig(Strict):
    """Normal-force bounds and the grip target [N]."""

    min_n: NonNegativeFloat = 0.3
    max_n: PositiveFloat = 8.0
    target_n: PositiveFloat = 1.5

    @model_validator(mode="after")
    def _order(self) -> NormalForceConfig:
        if not self.min_n <= self.target_n <= self.max_n:
            raise ValueError(
                f"need min_n ≤ target_n ≤ max_n, got {self.min_n}, {self.target_n}, {self.max_n}"
            )
        return self


# Solver names qproll knows: its own persistent back ends and qpsolvers' names (whether one is installed
# is checked by ``qproll validate``, not here).
KNOWN_SOLVERS = (
    "daqp",
    "proxqp",
    "osqp",
    "quadprog",
    "piqp",
    "clarabel",
    "cvxopt",
    "ecos",
    "gurobi",
    "highs",
    "hpipm",
    "mosek",
    "qpalm",
    "qpoases",
    "qpswift",
    "scs",
)


class SolverConfig(Strict):
    """QP solver by name (one of :data:`KNOWN_SOLVERS`, or ``qpsolvers:<name>`` to go through qpsolvers)
    and its tolerance."""

    name: str = "daqp"
    tolerance: PositiveFloat = 1e-7
    # A wall-clock bound on one solve keeps a real-time loop on schedule. It applies against a real-time
    # hand only (plant.kind hardware, not in lockstep): in simulation a solve is bounded by its iteration
    # limit alone, so that a run's outcome never depends on how loaded the machine is. 0: no bound.
    time_limit_s: NonNegativeFloat = 0.002

    @field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        if v.removeprefix("qpsolvers:") not in KNOWN_SOLVERS:
            raise ValueError(
                f"unknown QP solver {v!r}; expected one of {', '.join(KNOWN_SOLVERS)} "
                "(or qpsolvers:<name> for qpsolvers' interface to it)"
            )
        return v


class ControllerConfig(Strict):
    """Which controller, and its weights, gains and limits.

    ``kind``: ``qp`` (qproll's per-tick QP with feedback), ``feedforward`` (the paper's Ω inversion,
    open loop) or ``feedforward+feedback`` (the paper's controller with its feedback).
    """

    kind: Literal["qp", "feedforward", "feedforward+feedback"] = "qp"
    solver: SolverConfig = Field(default_factory=SolverConfig)
    weights: WeightsConfig = Field(default_factory=WeightsConfig)
    gains: GainsConfig = Field(default_factory=GainsConfig)
    friction: FrictionConfig = Field(default_factory=FrictionConfig)
    normal_force: NormalForceConfig = Field(default_factory=NormalForceConfig)
    cap_margin_rad: NonNegativeFloat = 0.1
    smoothing: bool = True
    assembly: Literal["auto", "numpy", "compiled"] = "auto"


# --------------------------------------------------------------------------------------------------
# Plant


class FrameStreamConfig(Strict):
    """A simulated sensor's frames: captured at ``rate_hz``, each delivered ``latency_s`` after its
    capture, with the sensor's noise or (``noise: false``) exact."""

    rate_hz: PositiveFloat
    latency_s: NonNegativeFloat
    noise: bool = True


class TactileSensorConfig(FrameStreamConfig):
    """Simulated Visiflex: frame rate, latency, noise (wrench noise is shaped by K), drift, dropouts."""

    rate_hz: PositiveFloat = 60.0
    latency_s: NonNegativeFloat = 0.01
    deflection_noise_rad: NonNegativeFloat = 2e-4
    deflection_noise_m: NonNegativeFloat = 5e-6
    location_noise_rad: NonNegativeFloat = 0.01
    bias_drift_per_sqrt_s: NonNegativeFloat = 1e-5
    dropout_probability: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0


class VisionSensorConfig(FrameStreamConfig):
    """Object-pose tracker: rate, latency and noise."""

    rate_hz: PositiveFloat = 30.0
    latency_s: NonNegativeFloat = 0.03
    position_noise_m: NonNegativeFloat = 3e-4
    rotation_noise_rad: NonNegativeFloat = 3e-3


class EncoderConfig(Strict):
    noise_rad: NonNegativeFloat = 0.0


class SimConfig(Strict):
    """MuJoCo plant settings."""

    timestep_s: PositiveFloat = 0.001
    integrator: Literal["implicitfast", "implicit", "RK4", "Euler"] = "implicitfast"
    # MuJoCo's constraint solver. PGS: on these small grasps (a dozen constraint rows, ~30 dofs) the same
    # trajectory as Newton for a third less work per step (docs/sim.md §Performance).
    solver: Literal["PGS", "Newton", "CG"] = "PGS"
    contact_solref_s: PositiveFloat = 0.002
    tactile: TactileSensorConfig = Field(default_factory=TactileSensorConfig)
    vision: VisionSensorConfig = Field(default_factory=VisionSensorConfig)
    encoders: EncoderConfig = Field(default_factory=EncoderConfig)


class LatencyConfig(Strict):
    """The hand's latency: a command takes effect ``command_s`` after it is written, a joint reading is
    ``state_s`` old when it arrives. The simulated plant models it (``sim.latency.LatentPlant``) and the
    controller predicts the joints over it (``qproll.control.latency``); 0 and 0: neither does anything.
    ``plant.latency: measured`` takes both from the hardware file the task names
    (``plant.hardware.servo_map``), where ``python -m hardware.bench latency`` writes what the hand's
    driver measured (:meth:`PlantConfig.hand_latency`)."""

    command_s: NonNegativeFloat = 0.0
    state_s: NonNegativeFloat = 0.0


class PlantConfig(Strict):
    """Which plant runs the task. ``hardware`` is validated by the driver's own schema
    (``hardware.config.HardwareConfig``) when the hardware plant is built."""

    kind: Literal["sim", "hardware"] = "sim"
    seed: int = 0
    sim: SimConfig = Field(default_factory=SimConfig)
    latency: LatencyConfig | Literal["measured"] = Field(default_factory=LatencyConfig)
    hardware: dict[str, Any] = Field(default_factory=dict)

    def hand_latency(self, base_dir: Path) -> LatencyConfig:
        """The latency the simulated plant models and the controller predicts over: ``latency`` as
        given, or with ``measured`` the ``latency`` recorded in the hardware file
        ``plant.hardware.servo_map`` (relative to ``base_dir``, the task file's folder)."""
        if self.latency != "measured":
            return self.latency
        name = self.hardware.get("servo_map")
        if name is None:
            raise QprollError("plant.latency: measured needs plant.hardware.servo_map (the hardware file)")
        import yaml

        path = (base_dir / name).resolve()
        doc = yaml.safe_load(path.read_text()) or {}
        if "latency" not in doc:
            raise QprollError(
                f"plant.latency: measured, but {path} records no latency (python -m hardware.bench latency)"
            )
        return LatencyConfig.model_validate(doc["latency"])

    @property
    def real_time(self) -> bool:
        """Whether the plant keeps its own clock (a hand not in lockstep): the loop must then keep time."""
        return self.kind == "hardware" and not self.hardware.get("lockstep", False)


class LoopConfig(Strict):
    """The control loop: its rate, the run's length (default: the motion's duration), how long a finger
    may be out of contact before the run stops with "grasp lost", and how long the plant may keep asking
    to hold (a safety supervisor) before the run stops with "safe stop"."""

    rate_hz: PositiveFloat = 500.0
    duration_s: PositiveFloat | None = None
    grasp_loss_timeout_s: PositiveFloat = 0.05
    hold_timeout_s: PositiveFloat = 0.2


class SuccessConfig(Strict):
    """What makes a run a success (:mod:`qproll.apps.success` applies it to the run's summary): the
    object follows the desired motion closely enough, and the grasp holds throughout."""

    # The object's pose error, RMS over the run and at its end: rotation [rad], translation [m].
    max_tracking_rms_rad: PositiveFloat = 0.05
    max_final_error_rad: PositiveFloat = 0.05
    max_tracking_rms_m: PositiveFloat = 0.005
    max_final_error_m: PositiveFloat = 0.005
    # The grasp: every normal force at least this [N], every contact's accumulated slip at most this [m].
    min_normal_force_n: NonNegativeFloat = 0.1
    max_slip_m: PositiveFloat = 0.003


class TaskConfig(Strict):
    """A whole task file: the hand, the object on its environment joint, the initial grasp, the desired
    motion, the controller, the loop, the plant and the success criteria, one section each."""

    name: str
    description: str = ""
    hand: HandConfig
    object: ObjectConfig
    initial_grasp: InitialGraspConfig
    motion: MotionConfig
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    loop: LoopConfig = Field(default_factory=LoopConfig)
    plant: PlantConfig = Field(default_factory=PlantConfig)
    success: SuccessConfig = Field(default_factory=SuccessConfig)
    # Directory of the task file, for resolving relative paths (not a YAML key).
    _base_dir: Path = Path()
    # The file and its key-path → line index, for errors found after parsing (see :meth:`error`).
    _file: str = "<string>"
    _lines: dict = PrivateAttr(default_factory=dict)

    @model_validator(mode="after")
    def _cross(self) -> TaskConfig:
        problems: list[tuple[tuple[str | int, ...], str, Any]] = []
        names = {f.name for f in self.hand.fingers}
        shape = self.object.shape
        seen: set[str] = set()
        for i, c in enumerate(self.initial_grasp.contacts or []):
            loc = ("initial_grasp", "contacts", i)
            if c.finger not in names:
                problems.append(((*loc, "finger"), f"unknown finger; the hand has {sorted(names)}", c.finger))
            elif c.finger in seen:
                problems.append(((*loc, "finger"), "this finger already has a contact", c.finger))
            seen.add(c.finger)
            if isinstance(shape, CylinderShape):
                band = shape.usable_half_length_m or shape.half_length_m
                if c.azimuth_rad is None:
                    problems.append((loc, "a contact on a cylinder needs azimuth_rad", None))
                if abs(c.height_m) > band:
                    problems.append(
                        ((*loc, "height_m"), f"outside the cylinder's usable band |z| ≤ {band} m", c.height_m)
                    )
                if c.direction is not None:
                    problems.append(
                        ((*loc, "direction"), "a contact on a cylinder is placed by azimuth_rad", c.direction)
                    )
            else:
                if c.direction is None:
                    problems.append(
                        (loc, f"a contact on a {shape.type} needs a direction (unit vector)", None)
                    )
                if c.azimuth_rad is not None:
                    problems.append(
                        (
                            (*loc, "azimuth_rad"),
                            f"azimuth_rad is for cylinders; a contact on a {shape.type} is placed by direction",
                            c.azimuth_rad,
                        )
                    )
        if self.initial_grasp.contacts is not None:
            missing = sorted(names - seen)
            if missing:
                problems.append(
                    (("initial_grasp", "contacts"), f"no contact given for finger(s) {missing}", None)
                )
        jointed = self.object.environment.type in ("hinge", "screw")
        for i, w in enumerate(self.motion.waypoints or []):
            loc = ("motion", "waypoints", i)
            if w.angle_rad is not None and w.rotation_rad is not None:
                problems.append((loc, "give angle_rad or rotation_rad, not both", None))
            if w.angle_rad is not None and not jointed:
                problems.append(
                    (
                        (*loc, "angle_rad"),
                        "angle_rad needs a hinge or screw environment "
                        f"(object.environment.type is {self.object.environment.type!r}); use rotation_rad",
                        w.angle_rad,
                    )
                )
        if problems:
            raise ValidationError.from_exception_data(
                "TaskConfig",
                [
                    InitErrorDetails(type=PydanticCustomError("value_error", msg), loc=loc, input=value)
                    for loc, msg, value in problems
                ],
            )
        return self

    def model_path(self) -> Path:
        """Absolute path of the hand model file."""
        return (self._base_dir / self.hand.model_file).resolve()

    def run_duration_s(self) -> float:
        """How long ``qproll run`` runs the loop [s]: ``loop.duration_s``, else the motion's duration."""
        return self.loop.duration_s if self.loop.duration_s is not None else self.motion.duration_s()

    def error(self, path: tuple[str | int, ...], message: str) -> ConfigError:
        """A :class:`ConfigError` about key ``path`` (e.g. ``("initial_grasp", "contacts", 0)``) found
        after parsing, located in the task's file and line."""
        return self.errors([(path, message)])

    def errors(self, problems: list[tuple[tuple[str | int, ...], str]]) -> ConfigError:
        """One :class:`ConfigError` listing several (key path, message) problems found after parsing."""
        return ConfigError(
            self._file, [(_path_str(path), _locate(self._lines, path), msg) for path, msg in problems]
        )

    def section_error(self, e: ValidationError, path: tuple[str | int, ...], schema: str) -> ConfigError:
        """A :class:`ConfigError` for the section at key ``path`` that another schema (named ``schema``,
        e.g. the hardware driver's) rejected with ``e``."""
        return ConfigError(self._file, validation_problems(e, self._lines, path, schema))

    def summary(self) -> str:
        """One line about the task: fingers, object and joint, duration, loop rate, controller."""
        return (
            f"task {self.name!r}, {len(self.hand.fingers)} fingers, {self.object.shape.type} on a "
            f"{self.object.environment.type} joint, {self.run_duration_s():g} s at {self.loop.rate_hz:g} Hz, "
            f"controller {self.controller.kind} ({self.controller.solver.name})"
        )


# --------------------------------------------------------------------------------------------------
# Loading


class ConfigError(QprollError, ValueError):
    """A task file is invalid. The message names the file, the key path, the line, and what was
    expected."""

    def __init__(self, file: str, problems: list[tuple[str, int | None, str]]):
        self.file = file
        self.problems = problems
        lines = [
            f"{file}:{line if line is not None else '?'}: {path or '<root>'}: {msg}"
            for path, line, msg in problems
        ]
        super().__init__("invalid task file\n" + "\n".join(lines))


def validation_problems(
    e: ValidationError, lines: dict, prefix: tuple = (), schema: str = "task"
) -> list[tuple[str, int | None, str]]:
    """The errors of a pydantic validation as :class:`ConfigError` problems (key path, line, message); the
    validated data sits at key path ``prefix`` of the file and belongs to ``schema`` (named in messages)."""
    problems = []
    for err in e.errors():
        loc = (*prefix, *err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = f"unknown key (not part of the {schema} schema)"
        elif err["type"] == "missing":
            msg = "required key is missing (Field required)"
        elif "input" in err and not isinstance(err["input"], dict):
            msg = f"{msg} (got {err['input']!r})"
        problems.append((_path_str(loc), _locate(lines, loc), msg))
    return problems


def _locate(lines: dict, loc: tuple) -> int | None:
    # Walk back to the deepest prefix the YAML has (a missing key is reported at its parent).
    loc = tuple(x for x in loc if not (isinstance(x, str) and x in _UNION_TAGS))
    for n in range(len(loc), -1, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return None


_UNION_TAGS = {"cylinder", "sphere", "ellipsoid", "box"}


def _path_str(loc: tuple) -> str:
    out = ""
    for x in loc:
        if isinstance(x, int):
            out += f"[{x}]"
        elif x in _UNION_TAGS:
            continue
        else:
            out += ("." if out else "") + str(x)
    return out
