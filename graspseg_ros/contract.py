"""The topic, frame and unit contract of the graspseg_ros graph, in one place.

Every node takes these names as defaults (a real robot remaps them); docs/topics.md is the human-readable copy and
test/test_contract.py checks that the two agree and that the sim bridge publishes what is written here.

Types are ROS interface names (``pkg/msg/Type``) as strings so this module stays ROS-free.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class Direction(str, Enum):
    """Who produces an endpoint, seen from the sim bridge / camera driver side of the graph."""

    PUBLISH = "publish"
    SUBSCRIBE = "subscribe"
    SERVICE = "service"
    ACTION = "action"
    CLIENT = "client"  # the owner calls this service / sends goals to this action


@dataclass(frozen=True)
class Endpoint:
    """One named topic, service or action of the graph."""

    name: str
    type: str
    direction: Direction
    owner: str  # node that publishes / serves it (for subscriptions: the node that listens)
    description: str
    evaluation_only: bool = False  # ground truth: never used by the perception or planning nodes


# Frames.
WORLD_FRAME = "world"
CAMERA_OPTICAL_FRAME = "camera_color_optical_frame"  # REP-103 optical axes: x right, y down, z forward
DEPTH_OPTICAL_FRAME = CAMERA_OPTICAL_FRAME  # depth is published aligned to colour: same frame, same intrinsics
TCP_FRAME = "graspseg_tcp"  # grasp frame: +z approach, +y jaw-closing axis, origin between the finger pads

# Encodings.
# The sim's object sets (ResetScene.object_source / split; docs/household_objects.md): 'novel' is the household
# categories held out of train / val / test.
OBJECT_SOURCES = ("random_urdfs", "primitives", "mixed", "dir", "household", "mixed_household")
OBJECT_SPLITS = ("train", "val", "test", "novel", "all")


def describe_objects(source: str = "mixed", split: str = "test", objects_dir: str | None = None) -> str:
    """An object set in words, for logs: 'every object in DIR', 'the test split of the objects in DIR',
    'the test split of the mixed objects', 'every household object'."""
    if source == "dir" or objects_dir:
        return (f"every object in {objects_dir}" if split == "all"
                else f"the {split} split of the objects in {objects_dir}")
    return f"every {source} object" if split == "all" else f"the {split} split of the {source} objects"

COLOR_ENCODING = "rgb8"
DEPTH_ENCODING = "32FC1"  # metres, NaN where invalid (16UC1 millimetres, 0 = invalid, is accepted by every consumer)
DEPTH_ENCODINGS_ACCEPTED = ("32FC1", "16UC1", "mono16")
INSTANCE_ENCODING = "mono16"  # 0 = not an object, 1..K instances

# The registry stages each node runs (`graspseg_ros.registry`): the node's parameters STAGE.method and STAGE.FIELD.
NODE_STAGES: dict[str, tuple[str, ...]] = {
    "segmentation": ("segmentation",),
    "grasp_detection": ("grasp_detection",),
    "object_grasp_matching": ("matching", "selection"),
    "monozone_view_alignment": ("view_alignment", "grasp_detection"),
}

# Topics, services and actions of the sim bridge (the camera + robot side of the graph).
COLOR_IMAGE = "/camera/color/image_raw"
DEPTH_IMAGE = "/camera/depth/image_raw"
COLOR_INFO = "/camera/color/camera_info"
DEPTH_INFO = "/camera/depth/camera_info"
CAMERA_POSE = "/camera/pose"
JOINT_STATES = "/joint_states"
CLOCK = "/clock"
GT_INSTANCES = "/sim/ground_truth/instances"
GT_OBJECTS = "/sim/ground_truth/objects"
ARM_TRAJECTORY = "/arm/joint_trajectory"
GRIPPER_COMMAND = "/gripper/command"
GRIPPER_STATE = "/gripper/state"
RESET_SCENE = "/sim/reset_scene"
CAPTURE = "/sim/capture"
CLEAR_HAND = "/sim/clear_hand"
ROBOT_DESCRIPTION = "/robot_description"  # std_msgs/String, the URDF the sim loaded; latched (transient local)
TF = "/tf"  # the camera and the robot's links, only where tf2_msgs imports (a full ROS install): not an Endpoint

# Segmentation.
SEG_INSTANCES = "/segmentation/instances"
SEG_OVERLAY = "/segmentation/overlay"
SEGMENT_SERVICE = "/segmentation/segment"

# Grasp detection and object-grasp matching.
GRASP_CANDIDATES = "/grasps/candidates"
GRASP_CANDIDATE_POSES = "/grasps/candidate_poses"
GRASP_MARKERS = "/grasps/markers"
GRASP_OVERLAY = "/grasps/overlay"
GRASPS_PER_OBJECT = "/grasps/per_object"
GRASP_SELECTED = "/grasps/selected"
GRASP_SELECTED_POSE = "/grasps/selected_pose"

# Monozone view alignment (MCIGP).
MONOZONE_ALIGN = "/monozone/align_and_detect"
MONOZONE_DEBUG = "/monozone/debug"
MONOZONE_RESET = "/monozone/reset_memory"
MONOZONE_AVOID_LAST = "/monozone/avoid_last_target"

# Arm execution.
EXECUTE_GRASP = "/arm/execute_grasp"
MOVE_CAMERA = "/arm/move_camera"
GO_HOME = "/arm/go_home"
ARM_PLANNED_TRAJECTORY = "/arm/planned_trajectory"  # dry run: the planned motion, for display only

SIM_ENDPOINTS: tuple[Endpoint, ...] = (
    Endpoint(COLOR_IMAGE, "sensor_msgs/msg/Image", Direction.PUBLISH, "sim_bridge",
             "colour image, rgb8, stamp shared by every image of one capture"),
    Endpoint(DEPTH_IMAGE, "sensor_msgs/msg/Image", Direction.PUBLISH, "sim_bridge",
             "depth aligned to colour, 32FC1 metres, NaN where invalid"),
    Endpoint(COLOR_INFO, "sensor_msgs/msg/CameraInfo", Direction.PUBLISH, "sim_bridge",
             "intrinsics of the colour image (plumb_bob, zero distortion)"),
    Endpoint(DEPTH_INFO, "sensor_msgs/msg/CameraInfo", Direction.PUBLISH, "sim_bridge",
             "intrinsics of the aligned depth image: identical to the colour ones"),
    Endpoint(CAMERA_POSE, "geometry_msgs/msg/PoseStamped", Direction.PUBLISH, "sim_bridge",
             "pose of camera_color_optical_frame in world at the capture stamp"),
    Endpoint(JOINT_STATES, "sensor_msgs/msg/JointState", Direction.PUBLISH, "sim_bridge",
             "arm and finger joints, rad / m"),
    Endpoint(ROBOT_DESCRIPTION, "std_msgs/msg/String", Direction.PUBLISH, "sim_bridge",
             "the URDF the sim loaded (meshes as file:// URIs), once, transient-local / reliable / depth 1"),
    Endpoint(CLOCK, "rosgraph_msgs/msg/Clock", Direction.PUBLISH, "sim_bridge", "simulation time"),
    Endpoint(GT_INSTANCES, "sensor_msgs/msg/Image", Direction.PUBLISH, "sim_bridge",
             "ground-truth instance labels aligned with depth, mono16, 0 = not an object", True),
    Endpoint(GT_OBJECTS, "graspseg_interfaces/msg/SimObjectArray", Direction.PUBLISH, "sim_bridge",
             "ground-truth object ids, labels and poses in world", True),
    Endpoint(GRIPPER_STATE, "graspseg_interfaces/msg/GripperState", Direction.PUBLISH, "sim_bridge",
             "measured opening (m), contact flag"),
    Endpoint(ARM_TRAJECTORY, "trajectory_msgs/msg/JointTrajectory", Direction.SUBSCRIBE, "sim_bridge",
             "arm (and optionally finger) trajectory, followed in sim time with position control"),
    Endpoint(GRIPPER_COMMAND, "graspseg_interfaces/msg/GripperCommand", Direction.SUBSCRIBE, "sim_bridge",
             "target opening (m) and force limit (N)"),
    Endpoint(RESET_SCENE, "graspseg_interfaces/srv/ResetScene", Direction.SERVICE, "sim_bridge",
             "rebuild the scene: type, object count, seed, object source, split, rest-width limit"),
    Endpoint(CAPTURE, "std_srvs/srv/Trigger", Direction.SERVICE, "sim_bridge",
             "render and publish one capture now"),
    Endpoint(CLEAR_HAND, "std_srvs/srv/Trigger", Direction.SERVICE, "sim_bridge",
             "take the objects touching the robot out of the scene (what a person does for a hand that cannot "
             "let go); the message names them"),
)

ARM_ENDPOINTS: tuple[Endpoint, ...] = (
    Endpoint(EXECUTE_GRASP, "graspseg_interfaces/action/ExecuteGrasp", Direction.ACTION, "arm_execution",
             "pick a grasp (camera frame at its stamp, world or base) and drop it in the bin or place it back"),
    Endpoint(MOVE_CAMERA, "graspseg_interfaces/action/MoveCamera", Direction.ACTION, "arm_execution",
             "put the eye-in-hand camera's optical frame at a pose"),
    Endpoint(GO_HOME, "std_srvs/srv/Trigger", Direction.SERVICE, "arm_execution",
             "move to the observation (home) pose"),
    Endpoint(ARM_TRAJECTORY, "trajectory_msgs/msg/JointTrajectory", Direction.PUBLISH, "arm_execution",
             "the planned arm motion, for the sim bridge or a real controller"),
    Endpoint(GRIPPER_COMMAND, "graspseg_interfaces/msg/GripperCommand", Direction.PUBLISH, "arm_execution",
             "jaw opening and force"),
    Endpoint(ARM_PLANNED_TRAJECTORY, "trajectory_msgs/msg/JointTrajectory", Direction.PUBLISH, "arm_execution",
             "dry run only: the whole planned motion of a goal, for display; never followed"),
    Endpoint(JOINT_STATES, "sensor_msgs/msg/JointState", Direction.SUBSCRIBE, "arm_execution",
             "measured joints: capture-time lookup of camera-frame grasps, stage completion"),
    Endpoint(GRIPPER_STATE, "graspseg_interfaces/msg/GripperState", Direction.SUBSCRIBE, "arm_execution",
             "contact stops the approach; the width judges the grasp"),
    Endpoint(GT_OBJECTS, "graspseg_interfaces/msg/SimObjectArray", Direction.SUBSCRIBE, "arm_execution",
             "sim only: object poses before and after a place-back for OS / OE", True),
)

SEGMENTATION_ENDPOINTS: tuple[Endpoint, ...] = (
    Endpoint(SEG_INSTANCES, "sensor_msgs/msg/Image", Direction.PUBLISH, "segmentation",
             "instance labels, mono16, 0 = not an object, 1..K, header copied from the depth"),
    Endpoint(SEG_OVERLAY, "sensor_msgs/msg/Image", Direction.PUBLISH, "segmentation",
             "rgb8 debug view: instances over the colour image (or the coloured depth)"),
    Endpoint(SEGMENT_SERVICE, "graspseg_interfaces/srv/SegmentDepth", Direction.SERVICE, "segmentation",
             "segment one depth image on request"),
    Endpoint(DEPTH_IMAGE, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "segmentation",
             "depth, 32FC1 m or 16UC1 mm, best-effort (connects to any driver QoS)"),
    Endpoint(DEPTH_INFO, "sensor_msgs/msg/CameraInfo", Direction.SUBSCRIBE, "segmentation",
             "intrinsics of the depth image"),
    Endpoint(COLOR_IMAGE, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "segmentation",
             "optional: background of the overlay"),
)

GRASP_ENDPOINTS: tuple[Endpoint, ...] = (
    Endpoint(GRASP_CANDIDATES, "graspseg_interfaces/msg/GraspArray", Direction.PUBLISH, "grasp_detection",
             "grasp candidates in the camera optical frame with instance ids, best first"),
    Endpoint(GRASP_CANDIDATE_POSES, "geometry_msgs/msg/PoseArray", Direction.PUBLISH, "grasp_detection",
             "the same candidates as poses, for standard consumers"),
    Endpoint(GRASP_MARKERS, "visualization_msgs/msg/MarkerArray", Direction.PUBLISH, "grasp_detection",
             "an arrow per candidate, green = high quality"),
    Endpoint(GRASP_OVERLAY, "sensor_msgs/msg/Image", Direction.PUBLISH, "grasp_detection",
             "rgb8 debug view: rectangles over the coloured depth and instances"),
    Endpoint(DEPTH_IMAGE, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "grasp_detection", "depth, best-effort"),
    Endpoint(DEPTH_INFO, "sensor_msgs/msg/CameraInfo", Direction.SUBSCRIBE, "grasp_detection", "intrinsics"),
    Endpoint(SEG_INSTANCES, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "grasp_detection",
             "instances of the same stamp as the depth"),
    Endpoint(GRASPS_PER_OBJECT, "graspseg_interfaces/msg/ObjectGraspsArray", Direction.PUBLISH,
             "object_grasp_matching", "every instance with its box, centroid, pixel count and grasps best first"),
    Endpoint(GRASP_SELECTED, "graspseg_interfaces/msg/Grasp", Direction.PUBLISH, "object_grasp_matching",
             "the grasp to execute, by the selection policy"),
    Endpoint(GRASP_SELECTED_POSE, "geometry_msgs/msg/PoseStamped", Direction.PUBLISH, "object_grasp_matching",
             "its pose, for standard consumers"),
    Endpoint(GRASP_CANDIDATES, "graspseg_interfaces/msg/GraspArray", Direction.SUBSCRIBE, "object_grasp_matching",
             "the detector's candidates"),
    Endpoint(SEG_INSTANCES, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "object_grasp_matching",
             "instance masks of the same stamp"),
    Endpoint(DEPTH_IMAGE, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "object_grasp_matching",
             "depth for 3D centroids, best-effort"),
    Endpoint(DEPTH_INFO, "sensor_msgs/msg/CameraInfo", Direction.SUBSCRIBE, "object_grasp_matching", "intrinsics"),
)

MONOZONE_ENDPOINTS: tuple[Endpoint, ...] = (
    Endpoint(MONOZONE_ALIGN, "std_srvs/srv/Trigger", Direction.SERVICE, "monozone_view_alignment",
             "align the camera on the next target and detect its grasps; the message ends with the final stamp"),
    Endpoint(MONOZONE_RESET, "std_srvs/srv/Trigger", Direction.SERVICE, "monozone_view_alignment",
             "forget the targets handed out (a new scene)"),
    Endpoint(MONOZONE_AVOID_LAST, "std_srvs/srv/Trigger", Direction.SERVICE, "monozone_view_alignment",
             "the last target handed out cannot be reached: avoid it until reset_memory"),
    Endpoint(GRASPS_PER_OBJECT, "graspseg_interfaces/msg/ObjectGraspsArray", Direction.PUBLISH,
             "monozone_view_alignment", "the target with its grasps (empty: nothing on the table)"),
    Endpoint(GRASP_SELECTED, "graspseg_interfaces/msg/Grasp", Direction.PUBLISH, "monozone_view_alignment",
             "the final grasp on the target"),
    Endpoint(GRASP_SELECTED_POSE, "geometry_msgs/msg/PoseStamped", Direction.PUBLISH, "monozone_view_alignment",
             "its pose"),
    Endpoint(MONOZONE_DEBUG, "sensor_msgs/msg/Image", Direction.PUBLISH, "monozone_view_alignment",
             "rgb8: each view with its alignment point, then the target mask and grasps"),
    Endpoint(CAPTURE, "std_srvs/srv/Trigger", Direction.CLIENT, "monozone_view_alignment",
             "sim: a capture after each move"),
    Endpoint(MOVE_CAMERA, "graspseg_interfaces/action/MoveCamera", Direction.CLIENT, "monozone_view_alignment",
             "the alignment moves"),
    Endpoint(DEPTH_IMAGE, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "monozone_view_alignment",
             "depth of each view, best-effort"),
    Endpoint(DEPTH_INFO, "sensor_msgs/msg/CameraInfo", Direction.SUBSCRIBE, "monozone_view_alignment",
             "intrinsics"),
    Endpoint(CAMERA_POSE, "geometry_msgs/msg/PoseStamped", Direction.SUBSCRIBE, "monozone_view_alignment",
             "camera pose of each view (world)"),
    Endpoint(SEG_INSTANCES, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "monozone_view_alignment",
             "instances of the final view (the promptable segmentation)"),
)

DECLUTTER_ENDPOINTS: tuple[Endpoint, ...] = (
    Endpoint(RESET_SCENE, "graspseg_interfaces/srv/ResetScene", Direction.CLIENT, "declutter",
             "sim only: a new scene per episode"),
    Endpoint(CAPTURE, "std_srvs/srv/Trigger", Direction.CLIENT, "declutter",
             "sim: one capture per attempt (a real camera streams; trigger_capture false)"),
    Endpoint(GO_HOME, "std_srvs/srv/Trigger", Direction.CLIENT, "declutter", "observation pose before each capture"),
    Endpoint(CLEAR_HAND, "std_srvs/srv/Trigger", Direction.CLIENT, "declutter",
             "sim only: an object stuck on the open fingers is taken off (clear_stuck_hand)"),
    Endpoint(EXECUTE_GRASP, "graspseg_interfaces/action/ExecuteGrasp", Direction.CLIENT, "declutter",
             "the selected grasp, in the camera frame at the capture stamp"),
    Endpoint(DEPTH_IMAGE, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "declutter",
             "stamps of captures, the depth image of each attempt"),
    Endpoint(SEG_INSTANCES, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "declutter", "stage timing"),
    Endpoint(SEG_OVERLAY, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "declutter", "attempt images"),
    Endpoint(GRASP_CANDIDATES, "graspseg_interfaces/msg/GraspArray", Direction.SUBSCRIBE, "declutter",
             "stage timing"),
    Endpoint(GRASP_OVERLAY, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "declutter", "attempt images"),
    Endpoint(GRASPS_PER_OBJECT, "graspseg_interfaces/msg/ObjectGraspsArray", Direction.SUBSCRIBE, "declutter",
             "objects seen (none: the table is clear) and alternatives to a grasp that failed before"),
    Endpoint(GRASP_SELECTED, "graspseg_interfaces/msg/Grasp", Direction.SUBSCRIBE, "declutter",
             "the grasp to execute"),
    Endpoint(MONOZONE_ALIGN, "std_srvs/srv/Trigger", Direction.CLIENT, "declutter",
             "with view_alignment: one alignment + detection per attempt instead of a capture"),
    Endpoint(MOVE_CAMERA, "graspseg_interfaces/action/MoveCamera", Direction.CLIENT, "declutter",
             "extra views when the observation pose shows nothing to grasp"),
    Endpoint(DEPTH_INFO, "sensor_msgs/msg/CameraInfo", Direction.SUBSCRIBE, "declutter",
             "the camera's footprint on the table (coverage views)"),
    Endpoint(CAMERA_POSE, "geometry_msgs/msg/PoseStamped", Direction.SUBSCRIBE, "declutter",
             "the camera pose at the observation pose (extra views are offsets from it)"),
    Endpoint(MONOZONE_RESET, "std_srvs/srv/Trigger", Direction.CLIENT, "declutter",
             "with view_alignment: a new episode's scene"),
    Endpoint(MONOZONE_AVOID_LAST, "std_srvs/srv/Trigger", Direction.CLIENT, "declutter",
             "with view_alignment: after a planning failure (no_ik, unreachable)"),
    Endpoint(MONOZONE_DEBUG, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "declutter",
             "with view_alignment: attempt images"),
    Endpoint(GT_OBJECTS, "graspseg_interfaces/msg/SimObjectArray", Direction.SUBSCRIBE, "declutter",
             "sim only: objects on the table / in the bin for the declutter rate", True),
    Endpoint(GT_INSTANCES, "sensor_msgs/msg/Image", Direction.SUBSCRIBE, "declutter",
             "sim only: the name of the object under each grasp, for the records", True),
)

ALL_ENDPOINTS: tuple[Endpoint, ...] = (SIM_ENDPOINTS + SEGMENTATION_ENDPOINTS + GRASP_ENDPOINTS + ARM_ENDPOINTS
                                       + MONOZONE_ENDPOINTS + DECLUTTER_ENDPOINTS)


def endpoints_of(owner: str, direction: Direction | None = None) -> tuple[Endpoint, ...]:
    """Endpoints of one node, optionally of one direction."""
    return tuple(e for e in ALL_ENDPOINTS if e.owner == owner and (direction is None or e.direction == direction))
