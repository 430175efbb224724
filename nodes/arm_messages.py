"""Messages <-> the arm library's types (`graspseg_ros.arm.pick`, `graspseg_ros.arm.arm_io`)."""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from graspseg_interfaces.action import ExecuteGrasp, MoveCamera
from graspseg_interfaces.msg import GripperState, SimObjectArray
from graspseg_nodes.conversions import header, pose_arrays, pose_stamped_msg, time_seconds
from graspseg_ros.arm.arm_io import GripperReading, ObjectBox
from graspseg_ros.arm.pick import CameraMoveResult, PickResult, StampedPose
from graspseg_ros.arm.trajectories import JointPath


def stamped_pose(msg: PoseStamped) -> StampedPose:
    """A goal's pose (a PoseStamped, or a Grasp: both carry ``header`` and ``pose``)."""
    position, quaternion = pose_arrays(msg.pose)
    return StampedPose(position, quaternion, msg.header.frame_id, time_seconds(msg.header.stamp))


def trajectory_msg(joint_names: list[str], path: JointPath) -> JointTrajectory:
    """A JointTrajectory to start on receipt (stamp 0); the first point at 1 ms at the earliest."""
    msg = JointTrajectory(joint_names=list(joint_names))
    for t, q, dq in zip(path.times, path.positions, path.velocities):
        point = JointTrajectoryPoint(positions=q.tolist(), velocities=dq.tolist())
        nanoseconds = int(round(max(float(t), 1e-3) * 1e9))
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(nanoseconds, 1_000_000_000)
        msg.points.append(point)
    return msg


def gripper_reading(msg: GripperState) -> GripperReading:
    return GripperReading(width=msg.width, target_width=msg.target_width, contact=msg.contact, moving=msg.moving)


def object_boxes(msg: SimObjectArray | None) -> dict[int, ObjectBox]:
    """The sim's ground-truth objects by label ({} before the first message)."""
    if msg is None:
        return {}
    out = {}
    for o in msg.objects:
        position, quaternion = pose_arrays(o.pose)
        lower = np.array([o.local_aabb_min.x, o.local_aabb_min.y, o.local_aabb_min.z])
        upper = np.array([o.local_aabb_max.x, o.local_aabb_max.y, o.local_aabb_max.z])
        out[o.label] = ObjectBox(position, quaternion, lower, upper)
    return out


def pick_result_msg(r: PickResult) -> ExecuteGrasp.Result:
    return ExecuteGrasp.Result(success=r.success, failure_reason=r.failure_reason, message=r.message,
                               os_score=float(r.os_score), oe_score=float(r.oe_score),
                               planning_time=float(r.planning_time_s), execution_time=float(r.execution_time_s))


def camera_result_msg(r: CameraMoveResult) -> MoveCamera.Result:
    result = MoveCamera.Result(success=r.success, message=r.message, position_error=r.position_error_m,
                               orientation_error=r.orientation_error_rad)
    if r.reached is not None:
        result.reached = pose_stamped_msg(r.reached.position, r.reached.quaternion,
                                          header(r.reached_frame, r.reached_stamp))
    return result
