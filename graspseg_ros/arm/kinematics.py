"""Robot kinematics on Pinocchio: forward kinematics, Jacobians and damped-least-squares inverse kinematics.

ROS-free and pybullet-free. A :class:`RobotKinematics` loads a URDF (the one the sim bridge generates, with its
``graspseg_tcp`` link) and works on the arm joints only, with an optional eye-in-hand camera frame; its IK is
:meth:`RobotKinematics.ik` (docs/kinematics.md). Conventions: poses are rigid transforms ``parent_T_child``
(position in m, quaternion xyzw, unit norm, w >= 0); ``a @ b`` composes them. Poses returned by
:meth:`RobotKinematics.fk` are in the URDF's root (robot base) frame. Orientation errors and joint values are rad.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from graspseg_ros.camera_model import matrix_to_quaternion, quaternion_to_matrix

DEFAULT_TCP_FRAME = "graspseg_tcp"
DEFAULT_CAMERA_FRAME = "graspseg_camera_optical"
# IK restarts after the attempt from the seed, and how many of them start near the seed (the rest: uniform). Fewer
# restarts leave some random reachable poses unsolved (docs/kinematics.md); restarts only cost time on hard (or
# unreachable) targets, where an attempt stalls out after a few tens of iterations.
DEFAULT_RESTARTS = 20
NEAR_SEED_RESTARTS = 2

_TWO_PI = 2.0 * math.pi
_EYE6 = np.eye(6)


# ----------------------------------------------------------------------------------------------------------------
# Rotation helpers (numpy, quaternion xyzw)
# ----------------------------------------------------------------------------------------------------------------


def rpy_to_matrix(rpy: Sequence[float]) -> np.ndarray:
    """Rotation of roll-pitch-yaw (rad) about the fixed axes x, then y, then z: Rz(yaw) Ry(pitch) Rx(roll).

    This is the URDF / pybullet ``getQuaternionFromEuler`` convention.
    """
    roll, pitch, yaw = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def rotation_angle(rotation: np.ndarray) -> float:
    """Angle (rad, in [0, pi]) of a 3x3 rotation matrix."""
    cos_angle = 0.5 * (float(np.trace(rotation)) - 1.0)
    sin_half = np.linalg.norm(rotation - rotation.T) / (2.0 * math.sqrt(2.0))  # = |sin(angle)|
    return float(math.atan2(sin_half, cos_angle))


def _finite_array(values: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        array = np.array(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be numeric with shape {shape}: {exc}") from None
    if array.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} contains non-finite values: {array}")
    return array


# ----------------------------------------------------------------------------------------------------------------
# Pose
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid transform ``parent_T_child``: ``position`` (3,) in m and unit ``quaternion`` (4,) xyzw.

    The quaternion is normalised on construction and stored with w >= 0. ValueError for non-finite values or a
    zero quaternion. ``a @ b`` is the composition (``a`` = parent_T_mid, ``b`` = mid_T_child).
    """

    position: np.ndarray
    quaternion: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))

    def __post_init__(self) -> None:
        position = _finite_array(self.position, (3,), "Pose.position")
        quaternion = _finite_array(self.quaternion, (4,), "Pose.quaternion (xyzw)")
        norm = float(np.linalg.norm(quaternion))
        if norm < 1e-9:
            raise ValueError(f"Pose.quaternion must be non-zero, got {quaternion}")
        quaternion = quaternion / norm
        if quaternion[3] < 0.0:
            quaternion = -quaternion
        position.setflags(write=False)
        quaternion.setflags(write=False)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "quaternion", quaternion)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def identity(cls) -> "Pose":
        return cls(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> "Pose":
        """From a 4x4 homogeneous transform (the rotation block is re-orthonormalised)."""
        m = _finite_array(matrix, (4, 4), "homogeneous matrix")
        u, _, vt = np.linalg.svd(m[:3, :3])
        rotation = u @ vt
        if np.linalg.det(rotation) < 0.0:
            raise ValueError("homogeneous matrix has a reflection (det < 0) in its rotation block")
        return cls(m[:3, 3].copy(), matrix_to_quaternion(rotation))

    @classmethod
    def from_rotation(cls, position: Sequence[float], rotation: np.ndarray) -> "Pose":
        """From a position (m) and a 3x3 rotation matrix."""
        matrix = np.eye(4)
        matrix[:3, :3] = _finite_array(rotation, (3, 3), "rotation matrix")
        matrix[:3, 3] = _finite_array(position, (3,), "position")
        return cls.from_matrix(matrix)

    @classmethod
    def from_xyz_rpy(cls, xyz: Sequence[float], rpy: Sequence[float]) -> "Pose":
        """From a position (m) and roll-pitch-yaw (rad, fixed axes x-y-z as pybullet and URDF)."""
        rpy_array = _finite_array(rpy, (3,), "rpy")
        return cls(_finite_array(xyz, (3,), "xyz"), matrix_to_quaternion(rpy_to_matrix(rpy_array)))

    @classmethod
    def from_se3(cls, placement: pin.SE3) -> "Pose":
        return cls(np.array(placement.translation), matrix_to_quaternion(np.array(placement.rotation)))

    # ------------------------------------------------------------------ views
    def rotation(self) -> np.ndarray:
        """3x3 rotation matrix."""
        return quaternion_to_matrix(self.quaternion)

    def matrix(self) -> np.ndarray:
        """4x4 homogeneous transform."""
        m = np.eye(4)
        m[:3, :3] = self.rotation()
        m[:3, 3] = self.position
        return m

    def se3(self) -> pin.SE3:
        return pin.SE3(self.rotation(), np.array(self.position))

    def rpy(self) -> np.ndarray:
        """Roll-pitch-yaw (rad, fixed axes x-y-z), the inverse of :meth:`from_xyz_rpy` (pitch in [-pi/2, pi/2])."""
        r = self.rotation()
        pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
        return np.array([math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])])

    # ------------------------------------------------------------------ algebra
    def inverse(self) -> "Pose":
        rotation_t = self.rotation().T
        return Pose.from_rotation(-rotation_t @ self.position, rotation_t)

    def __matmul__(self, other: "Pose") -> "Pose":
        if not isinstance(other, Pose):
            return NotImplemented
        rotation = self.rotation()
        return Pose.from_rotation(self.position + rotation @ other.position, rotation @ other.rotation())

    def transform_points(self, points: np.ndarray) -> np.ndarray:
        """Map points (N, 3) given in the child frame to the parent frame."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        return pts @ self.rotation().T + self.position

    def distance(self, other: "Pose") -> tuple[float, float]:
        """(position distance in m, rotation angle in rad) between this pose and ``other``."""
        angle = rotation_angle(self.rotation().T @ other.rotation())
        return float(np.linalg.norm(self.position - other.position)), angle

    def __repr__(self) -> str:
        p = ", ".join(f"{v:.4f}" for v in self.position)
        q = ", ".join(f"{v:.4f}" for v in self.quaternion)
        return f"Pose(position=[{p}], quaternion_xyzw=[{q}])"


def rotation_about_z(angle: float) -> Pose:
    """A pure rotation by ``angle`` (rad) about the z axis."""
    half = 0.5 * float(angle)
    return Pose(np.zeros(3), np.array([0.0, 0.0, math.sin(half), math.cos(half)]))


def interpolate_pose(start: Pose, end: Pose, fraction: float) -> Pose:
    """Linear interpolation of the position and slerp of the orientation; ``fraction`` 0 -> start, 1 -> end."""
    s = float(fraction)
    position = (1.0 - s) * start.position + s * end.position
    q0, q1 = start.quaternion, end.quaternion
    dot = float(np.dot(q0, q1))
    if dot < 0.0:  # shortest arc
        q1, dot = -q1, -dot
    if dot > 0.9995:
        quaternion = (1.0 - s) * q0 + s * q1
    else:
        theta = math.acos(min(1.0, dot))
        quaternion = (math.sin((1.0 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)
    return Pose(position, quaternion)


# ----------------------------------------------------------------------------------------------------------------
# IK settings and result
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _IKSettings:
    position_tolerance: float
    orientation_tolerance: float
    max_iterations: int
    damping: float
    min_damping: float
    orientation_weight: float
    max_step: float
    stall_iterations: int

    def __post_init__(self) -> None:
        positive = ("position_tolerance", "orientation_tolerance", "min_damping", "orientation_weight", "max_step")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"IK setting {name} must be finite and > 0, got {value}")
        if not (math.isfinite(self.damping) and self.damping >= 0.0):
            raise ValueError(f"IK setting damping must be finite and >= 0, got {self.damping}")
        if self.max_iterations < 1 or self.stall_iterations < 1:
            raise ValueError(f"max_iterations and stall_iterations must be >= 1, got {self.max_iterations}, "
                             f"{self.stall_iterations}")

    def converged(self, position_error: float, orientation_error: float) -> bool:
        return position_error <= self.position_tolerance and orientation_error <= self.orientation_tolerance

    def cost(self, position_error: float, orientation_error: float) -> float:
        """Residual in units of the tolerances (<= 2 when converged)."""
        return position_error / self.position_tolerance + orientation_error / self.orientation_tolerance


# ----------------------------------------------------------------------------------------------------------------
# IK result
# ----------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class IKResult:
    """Outcome of an IK solve.

    ``q`` (rad, order = arm joints) is the converged configuration, or the best one found when ``success`` is
    False; it is always within the joint limits. ``position_error`` (m) and ``orientation_error`` (rad) are the
    residuals of ``q``. ``iterations`` counts Newton steps over all attempts, ``restarts`` the attempts after the
    first. ``target`` is the pose that was actually solved (for :meth:`RobotKinematics.ik_top_down` it may be the
    requested pose rotated by 180 degrees about its z axis; ``flipped`` says so).
    """

    success: bool
    q: np.ndarray
    position_error: float
    orientation_error: float
    iterations: int
    restarts: int
    message: str
    target: Pose | None = None
    flipped: bool = False


# ----------------------------------------------------------------------------------------------------------------
# Robot kinematics
# ----------------------------------------------------------------------------------------------------------------


class RobotKinematics:
    """Kinematics of one arm loaded from a URDF with Pinocchio.

    ``arm_joints`` are the controlled joints (1-DoF revolute or prismatic), in the order of every ``q`` this class
    takes and returns; all other joints (the fingers) are locked at their neutral value. ``tcp_frame`` is the
    default frame of :meth:`fk`, :meth:`jacobian` and :meth:`ik`. ``hand_eye`` is the pose of the camera optical
    frame (REP-103) in ``flange_frame``; it adds the frame ``camera_frame`` to the model.
    """

    def __init__(
        self,
        urdf_path: str | Path,
        arm_joints: Sequence[str],
        tcp_frame: str = DEFAULT_TCP_FRAME,
        flange_frame: str | None = None,
        hand_eye: Pose | None = None,
        camera_frame: str = DEFAULT_CAMERA_FRAME,
    ) -> None:
        path = Path(urdf_path)
        if not path.is_file():
            raise ValueError(f"URDF {path} does not exist")
        if len(arm_joints) == 0 or len(set(arm_joints)) != len(arm_joints):
            raise ValueError(f"arm_joints must be non-empty and unique, got {list(arm_joints)}")
        if hand_eye is not None and flange_frame is None:
            raise ValueError("hand_eye needs flange_frame (the link the camera is mounted on)")
        full = pin.buildModelFromUrdf(str(path))
        self.model: pin.Model = self._reduce(full, arm_joints)
        self.arm_joints: tuple[str, ...] = tuple(arm_joints)
        self.urdf_path = path
        self.tcp_frame = tcp_frame
        self.flange_frame = flange_frame
        self.hand_eye = hand_eye
        self.camera_frame = camera_frame if hand_eye is not None else None
        if hand_eye is not None:
            self._add_camera_frame(flange_frame, hand_eye, camera_frame)  # type: ignore[arg-type]
        self.data: pin.Data = self.model.createData()
        # q index (model order) of each arm joint, in arm_joints order
        self._q_index = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in self.arm_joints])
        self._v_index = np.array([self.model.joints[self.model.getJointId(n)].idx_v for n in self.arm_joints])
        self.lower: np.ndarray = np.array(self.model.lowerPositionLimit)[self._q_index]
        self.upper: np.ndarray = np.array(self.model.upperPositionLimit)[self._q_index]
        self.velocity_limits: np.ndarray = np.array(self.model.velocityLimit)[self._v_index]
        if np.any(~np.isfinite(self.lower)) or np.any(~np.isfinite(self.upper)) or np.any(self.lower > self.upper):
            raise ValueError(f"arm joints need finite limits lower <= upper, got {self.lower} .. {self.upper}")
        self._wraps = (self.upper - self.lower) >= _TWO_PI  # a 2 pi shift stays within the limits
        self._clips = ~self._wraps
        self._any_wraps = bool(self._wraps.any())
        self._frame_ids: dict[str, int] = {}
        for name in (tcp_frame, flange_frame):
            if name is not None:
                self.frame_id(name)
        self._dof = len(self.arm_joints)

    @classmethod
    def from_description(cls, description: object, hand_eye: Pose | None = None) -> "RobotKinematics":
        """From an object with ``urdf_path``, ``arm_joints``, ``tcp_link`` and ``flange_link`` attributes (e.g.
        `graspseg_ros.arm.robot_models.RobotDescription`)."""
        try:
            return cls(description.urdf_path, description.arm_joints,  # type: ignore[attr-defined]
                       tcp_frame=description.tcp_link, flange_frame=description.flange_link,  # type: ignore
                       hand_eye=hand_eye)
        except AttributeError as exc:
            raise ValueError(f"not a robot description: {exc}") from None

    # ------------------------------------------------------------------ model construction
    @staticmethod
    def _reduce(full: pin.Model, arm_joints: Sequence[str]) -> pin.Model:
        names = [full.names[i] for i in range(1, full.njoints)]
        missing = [n for n in arm_joints if n not in names]
        if missing:
            raise ValueError(f"joints {missing} are not in the URDF (it has {names})")
        for name in arm_joints:
            joint = full.joints[full.getJointId(name)]
            if joint.nq != 1 or joint.nv != 1:
                raise ValueError(f"arm joint {name!r} must be a 1-DoF joint, it has nq={joint.nq}")
        lock = [full.getJointId(n) for n in names if n not in arm_joints]
        if not lock:
            return full
        return pin.buildReducedModel(full, lock, pin.neutral(full))

    def _add_camera_frame(self, flange_frame: str, hand_eye: Pose, camera_frame: str) -> None:
        if not self.model.existFrame(flange_frame):
            raise ValueError(f"flange frame {flange_frame!r} is not in the URDF")
        if self.model.existFrame(camera_frame):
            raise ValueError(f"camera frame name {camera_frame!r} is already used in the URDF")
        parent = self.model.frames[self.model.getFrameId(flange_frame)]
        placement = parent.placement * hand_eye.se3()
        frame = pin.Frame(camera_frame, parent.parentJoint, self.model.getFrameId(flange_frame), placement,
                          pin.FrameType.OP_FRAME)
        self.model.addFrame(frame)

    # ------------------------------------------------------------------ small helpers
    @property
    def dof(self) -> int:
        return self._dof

    def frame_id(self, frame: str | None) -> int:
        """Pinocchio id of a frame (link, joint or the camera frame); ``None`` = the TCP. ValueError if unknown."""
        name = self.tcp_frame if frame is None else frame
        fid = self._frame_ids.get(name)
        if fid is None:
            if not self.model.existFrame(name):
                raise ValueError(f"unknown frame {name!r}; the model has "
                                 f"{sorted({f.name for f in self.model.frames})}")
            fid = self.model.getFrameId(name)
            self._frame_ids[name] = fid
        return fid

    def frame_names(self) -> list[str]:
        return [f.name for f in self.model.frames]

    def _arm_q(self, q: object, what: str = "q") -> np.ndarray:
        return _finite_array(q, (self._dof,), f"{what} ({self._dof} arm joint values, rad)")

    def _model_q(self, q_arm: np.ndarray) -> np.ndarray:
        q = np.zeros(self.model.nq)
        q[self._q_index] = q_arm
        return q

    def q_from_joint_state(self, names: Sequence[str], positions: Sequence[float]) -> np.ndarray:
        """Arm configuration (rad, arm-joint order) picked out of a joint state (``sensor_msgs/JointState``-like
        names + positions, any order, extra joints such as the fingers ignored). ValueError if an arm joint is
        missing or a value is not finite."""
        if len(names) != len(positions):
            raise ValueError(f"joint state has {len(names)} names but {len(positions)} positions")
        lookup = dict(zip(names, positions))
        missing = [n for n in self.arm_joints if n not in lookup]
        if missing:
            raise ValueError(f"joint state lacks arm joints {missing}")
        return self._arm_q([lookup[n] for n in self.arm_joints], "joint state positions")

    def within_limits(self, q: np.ndarray, tolerance: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.lower - tolerance) and np.all(q <= self.upper + tolerance))

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """``q`` clipped to the joint limits."""
        return np.clip(q, self.lower, self.upper)

    def _project(self, q: np.ndarray) -> np.ndarray:
        """Back into the limits: joints whose range spans a full turn wrap by 2 pi (same pose), others clip."""
        if self._any_wraps:
            below, above = (q < self.lower) & self._wraps, (q > self.upper) & self._wraps
            if below.any() or above.any():
                q = q + _TWO_PI * below - _TWO_PI * above
        return np.clip(q, self.lower, self.upper)

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform random configuration within the joint limits (rad)."""
        return rng.uniform(self.lower, self.upper)

    # ------------------------------------------------------------------ kinematics
    def _placement(self, q_model: np.ndarray, fid: int) -> pin.SE3:
        pin.forwardKinematics(self.model, self.data, q_model)
        return pin.updateFramePlacement(self.model, self.data, fid)

    def fk(self, q: Sequence[float], frame: str | None = None) -> Pose:
        """Pose of ``frame`` (default: the TCP) in the robot base frame at arm configuration ``q`` (rad)."""
        placement = self._placement(self._model_q(self._arm_q(q)), self.frame_id(frame))
        return Pose.from_se3(placement)

    def camera_pose(self, q: Sequence[float]) -> Pose:
        """Pose of the eye-in-hand camera optical frame in the base frame: flange pose @ hand_eye."""
        if self.hand_eye is None:
            raise ValueError("this RobotKinematics has no hand_eye transform; pass hand_eye and flange_frame")
        return self.fk(q, self.flange_frame) @ self.hand_eye

    def jacobian(self, q: Sequence[float], frame: str | None = None) -> np.ndarray:
        """6xN frame Jacobian (rows: linear m/rad then angular rad/rad, base-aligned axes; LOCAL_WORLD_ALIGNED)."""
        q_model = self._model_q(self._arm_q(q))
        fid = self.frame_id(frame)
        j = pin.computeFrameJacobian(self.model, self.data, q_model, fid, pin.LOCAL_WORLD_ALIGNED)
        return np.array(j[:, self._v_index])

    def grasp_in_base(self, grasp_in_camera: Pose, q_at_capture: Sequence[float]) -> Pose:
        """A grasp given in the camera optical frame at capture time, expressed in the robot base frame."""
        return self.camera_pose(q_at_capture) @ grasp_in_camera

    # ------------------------------------------------------------------ inverse kinematics
    def ik(
        self,
        target: Pose,
        q_seed: Sequence[float],
        frame: str | None = None,
        *,
        position_tolerance: float = 1e-4,
        orientation_tolerance: float = 1e-3,
        max_iterations: int = 200,
        restarts: int = DEFAULT_RESTARTS,
        rng: np.random.Generator | None = None,
        damping: float = 0.1,
        min_damping: float = 1e-8,
        orientation_weight: float = 0.5,
        max_step: float = 0.5,
        stall_iterations: int = 15,
    ) -> IKResult:
        """Joint configuration (rad) that puts ``frame`` (default: the TCP) at ``target`` (base frame).

        Converged means position error <= ``position_tolerance`` (m) and orientation error <=
        ``orientation_tolerance`` (rad). ``max_iterations`` is per attempt; an attempt also ends after
        ``stall_iterations`` steps without a 10 % improvement. After a failed first attempt from ``q_seed``, up
        to ``restarts`` more start from random configurations: the first ``NEAR_SEED_RESTARTS`` near the seed
        (Gaussian, sigma = min(0.6 rad, a quarter of the joint range)), the rest uniform within the limits, drawn
        from ``rng`` (default: a fixed-seed generator, so a call is reproducible).

        Step: Levenberg-Marquardt-damped least squares with the base-aligned frame Jacobian (LOCAL_WORLD_ALIGNED)
        on the error (p_target - p, w log3(R_target R^T)) in the base frame, ``w = orientation_weight`` (m/rad); the
        damping added to J J^T is ``damping * |e|^2 + min_damping``, large far from the target and vanishing near it
        (fast final convergence even at singular targets). A step is scaled down to at most ``max_step`` rad per
        joint. Joints whose range spans a full turn wrap by 2 pi, the others are clamped to their limits (a joint
        sitting on a limit and pushed outwards is frozen for that step). The result is always honest: ``success``
        False with the best configuration found and its residual errors when nothing converged. ValueError for a
        malformed target or seed (non-finite values, wrong shape) or bad settings; an unreachable target is not an
        error (``success`` False).
        """
        if not isinstance(target, Pose):
            raise ValueError(f"target must be a Pose, got {type(target).__name__}")
        seed = self._arm_q(q_seed, "q_seed")
        settings = _IKSettings(position_tolerance, orientation_tolerance, max_iterations, damping, min_damping,
                               orientation_weight, max_step, stall_iterations)
        if restarts < 0:
            raise ValueError(f"restarts must be >= 0, got {restarts}")
        fid = self.frame_id(frame)
        generator = rng
        seed = self.clamp(seed)
        goal = target.se3()
        best: tuple[float, np.ndarray, float, float] | None = None
        total_iterations = 0
        for attempt in range(restarts + 1):
            if attempt == 0:
                start = seed
            else:
                generator = generator if generator is not None else np.random.default_rng(0)
                start = self._restart_configuration(seed, attempt, generator)
            q, pos_err, rot_err, iterations = self._solve(goal, start, fid, settings)
            total_iterations += iterations
            cost = settings.cost(pos_err, rot_err)
            if best is None or cost < best[0]:
                best = (cost, q, pos_err, rot_err)
            if settings.converged(pos_err, rot_err):
                q = self.unwrap_towards(q, seed)
                return IKResult(True, q, pos_err, rot_err, total_iterations, attempt,
                                f"converged after {total_iterations} iterations ({attempt} restarts)", target)
        assert best is not None
        _, q, pos_err, rot_err = best
        return IKResult(False, q, pos_err, rot_err, total_iterations, restarts,
                        f"did not converge in {restarts + 1} attempts: best residual {pos_err * 1000:.2f} mm, "
                        f"{math.degrees(rot_err):.3f} deg", target)

    def _restart_configuration(self, seed: np.ndarray, attempt: int, rng: np.random.Generator) -> np.ndarray:
        if attempt <= NEAR_SEED_RESTARTS:
            sigma = np.minimum(0.25 * (self.upper - self.lower), 0.6)
            return self.clamp(seed + rng.normal(0.0, 1.0, self._dof) * sigma)
        return self.random_configuration(rng)

    def _solve(self, goal: pin.SE3, start: np.ndarray, fid: int,
               settings: "_IKSettings") -> tuple[np.ndarray, float, float, int]:
        """One damped least-squares attempt from ``start``; returns (best q, pos err, rot err, iterations)."""
        model, data = self.model, self.data
        q = start.copy()
        q_model = self._model_q(q)
        best_q, best_pos, best_rot, best_cost = q.copy(), math.inf, math.inf, math.inf
        error = np.empty(6)
        stall = 0
        for iteration in range(settings.max_iterations + 1):
            q_model[self._q_index] = q
            pin.computeJointJacobians(model, data, q_model)
            placement = pin.updateFramePlacement(model, data, fid)
            error[:3] = goal.translation - placement.translation
            error[3:] = pin.log3(goal.rotation @ placement.rotation.T)
            pos_err, rot_err = math.sqrt(error[:3] @ error[:3]), math.sqrt(error[3:] @ error[3:])
            cost = settings.cost(pos_err, rot_err)
            stall = 0 if cost < 0.9 * best_cost else stall + 1
            if cost < best_cost:
                best_q, best_pos, best_rot, best_cost = q.copy(), pos_err, rot_err, cost
            if settings.converged(pos_err, rot_err):
                return best_q, best_pos, best_rot, iteration
            if stall >= settings.stall_iterations or iteration == settings.max_iterations:
                return best_q, best_pos, best_rot, iteration
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:, self._v_index]
            jac[3:] *= settings.orientation_weight
            error[3:] *= settings.orientation_weight
            dq = self._dls_step(jac, error, q, settings.damping * float(error @ error) + settings.min_damping)
            largest = float(np.max(np.abs(dq)))
            if largest > settings.max_step:
                dq *= settings.max_step / largest
            q = self._project(q + dq)
        return best_q, best_pos, best_rot, settings.max_iterations  # not reached

    def _dls_step(self, jac: np.ndarray, error: np.ndarray, q: np.ndarray, lam: float) -> np.ndarray:
        """Damped least-squares step J^T (J J^T + lam I)^-1 e; joints sitting on a limit that the step pushes
        further out are frozen (their column removed) and the step is solved again once."""
        dq = jac.T @ np.linalg.solve(jac @ jac.T + lam * _EYE6, error)
        blocked = ((q <= self.lower) & (dq < 0.0)) | ((q >= self.upper) & (dq > 0.0))
        blocked &= self._clips
        if not blocked.any():
            return dq
        active = ~blocked
        j = jac[:, active]
        dq = np.zeros(self._dof)
        dq[active] = j.T @ np.linalg.solve(j @ j.T + lam * _EYE6, error)
        return dq

    def unwrap_towards(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Shift joints by multiples of 2 pi towards ``reference`` where the limits allow (same pose, less motion)."""
        q = np.array(q, dtype=float)
        for i in range(self._dof):
            if self.upper[i] - self.lower[i] < _TWO_PI:
                continue
            shifted = q[i] - _TWO_PI * round((q[i] - reference[i]) / _TWO_PI)
            if self.lower[i] <= shifted <= self.upper[i]:
                q[i] = shifted
        return q

    def ik_top_down(self, target: Pose, q_seed: Sequence[float], **kw: object) -> IKResult:
        """IK modulo the parallel-jaw gripper's symmetry: solves ``target`` and ``target`` rotated 180 deg about its
        own z (approach) axis, and returns the converged solution closest to ``q_seed`` (least joint motion,
        Euclidean norm in rad). If neither converges, the one with the smaller residual is returned (success
        False). Keyword arguments go to :meth:`ik`; ``result.target`` / ``result.flipped`` say which was used.
        """
        if not isinstance(target, Pose):
            raise ValueError(f"target must be a Pose, got {type(target).__name__}")
        seed = self._arm_q(q_seed, "q_seed")
        flipped_target = target @ rotation_about_z(math.pi)
        candidates = []
        for flipped, pose in ((False, target), (True, flipped_target)):
            result = self.ik(pose, seed, **kw)  # type: ignore[arg-type]
            candidates.append(IKResult(result.success, result.q, result.position_error, result.orientation_error,
                                       result.iterations, result.restarts, result.message, pose, flipped))
        converged = [c for c in candidates if c.success]
        if converged:
            return min(converged, key=lambda c: float(np.linalg.norm(c.q - seed)))
        return min(candidates, key=lambda c: c.position_error + 0.1 * c.orientation_error)
