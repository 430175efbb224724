# Parameters of the arm_execution node (nodes/arm_execution.py declares each with the same default).
/**:
  ros__parameters:
    robot: panda                 # panda | ur5: URDF, joints, TCP and home as the sim bridge builds them
    urdf_path: ""                # a real robot's URDF instead; then set arm_joints, flange_frame and home
    arm_joints: [""]
    flange_frame: ""
    home: [0.0]
    hand_eye:                    # pose of camera_color_optical_frame in the flange link (same as the sim's)
      xyz: [0.065, 0.0, 0.04]
      rpy: [0.0, 0.0, 1.5707963267948966]
    base_frame: ""               # '' = the URDF root link; 'world' is accepted too (base at the world origin)
    camera_frame: camera_color_optical_frame
    stamp_tolerance: 30.0        # s: camera-frame grasps older than this are stale
    joint_tolerance: 0.01        # rad
    stage_timeout: 15.0          # s beyond each path's own duration
    state_timeout: 3.0           # s of wall time without /joint_states
    gripper_timeout: 3.0         # s
    pick:
      pregrasp_distance: 0.10    # m back along the approach axis
      lift_height: 0.15          # m straight up
      approach_speed: 0.08       # m/s
      lift_speed: 0.15           # m/s
      open_margin: 0.02          # m added to the grasp width when opening
      grip_effort: 40.0          # N per finger
      empty_width: 0.004         # m: jaws closer than this hold nothing
      max_opening: 0.08          # m
      early_contact_distance: 0.03  # m: contact further than this before the grasp = collision on approach
      release_tries: 3           # re-openings over the bin while a finger still touches something: after moving up,
                                 #   after closing again (release_tries - 2 times), after a tilt; then stuck_in_hand
      bin_position: [-0.06, 0.55, 0.25]  # TCP above the bin (base frame)
      reach_tilts: [15.0, 30.0]  # deg: a grasp the arm has no IK for as given (past its reach straight down) is
                                 #   tried tilted by these, the hand leaning back towards the base; [0.0] = never
    workspace:                   # box (base frame, m) a grasp must lie in
      lower: [0.05, -0.7, -0.05]
      upper: [1.0, 0.7, 0.6]
