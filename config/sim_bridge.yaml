# Parameters of the sim_bridge node and their defaults, written by scripts/config_files.py from the settings in the
# code (SimBridgeConfig; docs/architecture.md). To run with other values, pass a copy of this file or override one
# value (graspseg-launch GRAPH --set sim_bridge.NAME=VALUE).
/**:
  ros__parameters:
    robot: panda  # pybullet_data's Franka with its hand, or example-robot-data's UR5 with the composed Panda gripper (panda | ur5)
    gui: false  # pybullet GUI window (needs a display)
    real_time_factor: 1.0  # sim seconds per wall second; 0 = as fast as the CPU allows
    capture_rate_hz: 1.0  # captures per second of sim time; 0 = only on /sim/capture
    state_rate_hz: 50.0  # /joint_states and /gripper/state per second of sim time
    ground_truth_rate_hz: 5.0  # /sim/ground_truth/objects per second of sim time (also sent with every capture)
    renderer: tiny  # pybullet's TinyRenderer on the CPU, or OpenGL (needs the GUI or EGL) (tiny | opengl)
    publish_tf: true  # /tf when tf2_msgs is importable (not with the PyPI wheels)
    sleep_resting_objects: true  # Bullet stops simulating an object that has been still for 2 s until something touches it (a 100-object packed scene steps about 10x faster)
    empty_bin: true  # an object that has rested in the bin for 1 s leaves the world and is reported where it lay: the bin never fills up and its pile costs no physics
    camera:
      width_px: 640  # image width
      height_px: 480  # image height
      fx_px: 0.0  # focal length along x; 0 = the RealSense-D435-colour-like value for the size
      fy_px: 0.0  # focal length along y; 0 = the D435-like value
      cx_px: 0.0  # principal point x; 0 = the D435-like value (the image centre)
      cy_px: 0.0  # principal point y; 0 = the D435-like value (the image centre)
      min_depth_m: 0.1  # nearer is invalid (NaN)
      max_depth_m: 3.0  # farther is invalid (NaN)
    hand_eye:
      xyz_m: [0.065, 0.0, 0.04]  # position in the hand link (panda_hand, or gripper_hand on the UR5)
      rpy_rad: [0.0, 0.0, 1.5707963267948966]  # roll, pitch, yaw (fixed axes x, y, z); image "up" points away from the robot at the home pose
    noise:
      enabled: false  # UOIS-style multiplicative gamma + Gaussian-process depth noise
      seed: 0  # seed of the noise
    overhead:
      enabled: false  # publish the overhead camera with every capture
      xyz_m: [0.5, 0.0, 1.0]  # position of its optical frame in world
      rpy_rad: [3.141592653589793, 0.0, -1.5707963267948966]  # orientation of its optical frame in world (roll, pitch, yaw)
    table:
      size_x_m: 0.8  # along world x (top at z = 0, centre at x = 0.5)
      size_y_m: 1.2  # along world y
    scene:
      type: pile  # dropped heap or upright and separated (pile | packed)
      num_objects: 10  # objects asked for (1..100)
      seed: 0  # object choice and placement
      source: mixed  # the object catalogue (random_urdfs | primitives | mixed | dir | household | mixed_household)
      split: train  # the catalogue's split (train | val | test | novel | all)
      objects_dir: ""  # folder searched for *.urdf when source = dir
      random_urdf_scale: 0.6  # scale of pybullet's random_urdfs
      settle_time_s: 2.0  # sim time to let a pile come to rest
      max_rest_width_m: 0.0  # > 0: only objects whose narrower side lying flat is at most this (0 = all)
      max_reach_m: 0.78  # packed objects lie with their centre at most this far (horizontally) from the robot's base, where a top-down grasp reaches them; 0 = the whole table
