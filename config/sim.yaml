# Parameters of the sim_bridge node (sim_bridge/node.py declares each with the same default).
/**:
  ros__parameters:
    robot: panda                 # panda (pybullet_data Franka with its hand) | ur5 (example-robot-data + composed gripper)
    gui: false                   # pybullet GUI window (needs a display)
    real_time_factor: 1.0        # sim seconds per wall second; 0 = as fast as the CPU allows
    capture_rate: 1.0            # Hz of sim time; 0 = only on /sim/capture
    state_rate: 50.0             # Hz of sim time for /joint_states and /gripper/state
    ground_truth_rate: 5.0       # Hz of sim time for /sim/ground_truth/objects (also sent with every capture)
    renderer: tiny               # tiny (CPU TinyRenderer) | opengl (needs GUI or EGL)
    publish_tf: true             # /tf when tf2_msgs is importable (not with the PyPI wheels)
    camera:
      width: 640
      height: 480
      fx: 0.0                    # 0 = RealSense-D435-colour-like value for the size
      fy: 0.0
      cx: 0.0
      cy: 0.0
      min_depth: 0.1             # m, nearer is invalid (NaN)
      max_depth: 3.0             # m, farther is invalid (NaN)
    hand_eye:                    # pose of camera_color_optical_frame in the robot's flange link
      xyz: [0.065, 0.0, 0.04]    # m
      rpy: [0.0, 0.0, 1.5707963267948966]   # rad; image "up" points away from the robot at the home pose
    noise:
      enabled: false             # UOIS-style multiplicative gamma + Gaussian-process depth noise
      seed: 0
    overhead:                    # optional fixed camera (/overhead_camera/...)
      enabled: false
      xyz: [0.5, 0.0, 1.0]
      rpy: [3.141592653589793, 0.0, -1.5707963267948966]
    table:
      size_x: 0.8                # m, along world x (top at z = 0, centre at x = 0.5)
      size_y: 1.2
    scene:                       # the scene built at start-up; /sim/reset_scene builds others
      type: pile                 # pile | packed
      num_objects: 10            # 1..100
      seed: 0
      source: mixed              # random_urdfs | primitives | mixed | dir
      split: train               # train | val | test | all
      objects_dir: ""            # folder searched for *.urdf when source = dir
      random_urdf_scale: 0.6
      settle_time: 2.0           # s of sim time to let a pile come to rest
      max_rest_width: 0.0        # m; > 0 = only objects whose narrower side lying flat is at most this (0 = all)
