# Parameters of the arm_execution node and their defaults, written by scripts/config_files.py from the settings in the
# code (ArmConfig, PickConfig, GripperSpec; docs/architecture.md). To run with other values, pass a copy of this file
# or override one value (graspseg-launch GRAPH --set arm_execution.NAME=VALUE).
/**:
  ros__parameters:
    robot: panda  # robot model (URDF, joints, TCP and home of graspseg_ros.arm.robot_models) (panda | ur5)
    urdf_path: ""  # a real robot's URDF instead of robot (then arm_joints, flange_frame and home_rad are needed too)
    arm_joints: []  # with urdf_path: the arm's joints in command order
    flange_frame: ""  # with urdf_path: the link the hand and the camera are mounted on
    home_rad: []  # with urdf_path: the observation pose, one value per arm joint
    hand_eye:
      xyz_m: [0.065, 0.0, 0.04]  # position of the optical frame in the flange link
      rpy_rad: [0.0, 0.0, 1.5707963267948966]  # its roll, pitch, yaw about the fixed x, y, z
    base_frame: ""  # frame name of the robot base ('' = the URDF's root link; 'world' is accepted as the same frame: the base at the origin)
    camera_frame: camera_color_optical_frame  # frame of grasps given in the camera, resolved with the joint states at their stamp
    stamp_tolerance_s: 30.0  # camera-frame grasps older than this (by joint-state time) are stale
    joint_tolerance_rad: 0.01  # a stage is reached when every joint is this close to its end
    stage_timeout_s: 15.0  # time a stage may take beyond its path's own duration
    state_timeout_s: 3.0  # wall time without joint states after which a stage fails
    first_state_timeout_s: 20.0  # wall time a node that has had no joint state yet waits for its first (its subscription may still be matching the driver's)
    gripper_timeout_s: 3.0  # time the jaws get to settle
    dry_run: false  # plan every pick, camera move and go-home exactly as usual from the measured joint states, publish the plan on /arm/planned_trajectory and send nothing to /arm/joint_trajectory or /gripper/command (the arm never moves); results say 'dry run' and success stays false
    pick:
      pregrasp_distance_m: 0.1  # the pre-grasp pose lies this far back along the approach axis
      approach_overshoot_m: 0.01  # the straight approach aims this far past the grasp (it stops on finger contact)
      lift_height_m: 0.15  # straight up in the base frame after closing
      approach_speed_mps: 0.08  # peak TCP speed of the straight approach
      lift_speed_mps: 0.15  # peak TCP speed of the lift and the place-back
      grip_effort_n: 40.0  # force limit per finger when closing
      empty_width_m: 0.004  # jaws closed further than this hold nothing
      early_contact_distance_m: 0.03  # finger contact further than this before the grasp pose is a collision on approach
      release_tries: 3  # openings over the bin while something touches a finger: after moving up, after closing the jaws again (release_tries - 2 times), after tilting the hand; then stuck_in_hand
      max_approach_tilt_deg: 90.0  # approach directions further than this from straight down are refused
      bin_position_m: [-0.06, 0.55, 0.25]  # TCP above the bin (base frame), jaws down
      workspace:
        lower_m: [0.05, -0.7, -0.05]  # lower corner (x, y, z) in the base frame
        upper_m: [1.0, 0.7, 0.6]  # upper corner (x, y, z) in the base frame
      reach_tilts_deg: [15.0, 30.0]  # a grasp the arm cannot reach as given is tried tilted by these, in order, the hand leaning back towards the base (pick_planning.reach_tilts); [] = never
    gripper:
      max_opening_m: 0.08  # largest distance between the finger pads
      finger_length_m: 0.036  # from the TCP up to the palm's underside
      tip_beyond_tcp_m: 0.0088  # the finger tips reach this far past the TCP along the approach (the TCP is the pads' middle, not their lower end)
      finger_thickness_m: 0.02  # a finger along the closing axis at its tip, from the pad outwards
      finger_base_thickness_m: 0.027  # the same where the finger meets the palm (it flares upwards)
      finger_width_m: 0.024  # a finger across the closing axis
      pad_width_m: 0.02  # the finger pads' contact width across the closing axis (a grasp rectangle's height)
      palm_length_m: 0.2  # the palm's footprint along the closing axis
      palm_width_m: 0.048  # the palm's footprint across the closing axis
      open_margin_m: 0.02  # the hand opens this much wider than a grasp's width before it goes down (at most max_opening_m); the clearance check tests that opening
