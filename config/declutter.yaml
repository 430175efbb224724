# Parameters of the declutter task node (nodes/declutter.py declares each with the same default).
/**:
  ros__parameters:
    scenario: mid                # mid (20 pile) | high (50 pile) | dense (100 packed) | packed (20) | pile (10)
    scene_type: ""               # '' = the scenario's; pile | packed
    num_objects: 0               # 0 = the scenario's
    split: ""                    # '' = the scenario's (test); train | val | test | all
    object_source: ""            # '' = the scenario's (mixed); random_urdfs | primitives | mixed | dir
    objects_dir: ""              # folder of URDFs with object_source dir
    robot: panda                 # recorded with the results (the sim bridge's and the arm's robot decide)
    seed: 0                      # episode i uses seed + i
    max_rest_width: 0.0          # m; > 0 = only objects whose narrower side lying flat is at most this wide (what a
                                 #   top-down grasp can hold); 0 = every object of the split
    episodes: 1
    reset_scene: true            # /sim/reset_scene before each episode (sim only)
    trigger_capture: true        # /sim/capture; false = wait for the camera driver's next depth image
    view_alignment: false        # true: each attempt calls /monozone/align_and_detect (monozone_view_alignment moves
                                 #   the camera and detects) instead of one capture at the observation pose
    align_timeout: 120.0         # s for one alignment + detection
    extra_views: [0.15, 0.0, -0.15, 0.0, 0.0, 0.2, 0.0, -0.2]  # m: (dx, dy) world offsets of the camera from its
                                 #   observation pose, looked from in turn when that view shows nothing to grasp
                                 #   (objects beyond the fixed view's border); [] = the observation pose only
    object_views: 4              # then up to this many views from straight above objects that showed no grasp (an
                                 #   object cut by a view's border is whole and in the middle there); 0 = none
    object_view_pullbacks: [0.05, 0.1, 0.15]  # m: an object view the arm cannot reach is tried this much nearer
                                 #   the robot's base, in turn (the object then off the image centre)
    object_view_spacing: 0.08    # m: an object this close to where the camera already looked gets no view of its own
    move_timeout: 60.0           # s for one MoveCamera goal (extra views)
    settle_time: 0.5             # s after going home before using a free-running camera's image
    place_back: false            # put each object back after the lift (OS / OE mode)
    max_consecutive_failures: 3  # 3 as in the Fast UOIS experiment (whose GSR the targets quote), 2 as in VGN
    planning_failures_end_episode: false  # true: no_ik / unreachable (the hand never reached the object) count
                                 #   towards max_consecutive_failures; they always count as attempts
    retry_exclusion_radius: 0.03 # m: a grasp this close to one that already failed in the episode is not tried again
    collision_retry_radius: 0.1  # m: a grasp that met something on the way down may be tried again after a success
                                 #   within this distance of it (the neighbour it met may be what was taken away);
                                 #   0 = never (v6), a huge value = after any success (v7)
    max_attempts: 0              # 0 = 2 x objects + 5
    max_episode_time: 1800.0     # s of wall time
    perception_timeout: 30.0     # s from a capture to /grasps/per_object (then: node failure)
    recapture_after: 6.0         # s without an answer before the capture is repeated (a lost best-effort frame)
    startup_timeout: 90.0        # s to wait for expected_nodes before the first episode
    selection_timeout: 2.0       # s from /grasps/per_object to /grasps/selected
    execution_timeout: 180.0     # s for one ExecuteGrasp goal
    service_timeout: 30.0        # s for go-home and capture
    reset_timeout: 300.0         # s for a scene reset
    use_ground_truth: true       # sim only: count objects on the table / in the bin, name the grasped object
    graspable_width: 0.065       # m: objects left whose footprint is narrower count as graspable (DR of graspable)
    table_region:                # world box (m) of "on the table"
      lower: [0.08, -0.62, -0.03]
      upper: [0.92, 0.62, 0.6]
    bin_region:                  # world box (m) of "in the bin"
      lower: [-0.23, 0.38, -0.25]
      upper: [0.11, 0.72, 0.0]
    output_dir: runs
    run_name: ""                 # '' = declutter-<UTC time>
    save_images: true
    exit_when_done: true
    expected_nodes: [sim_bridge, segmentation, grasp_detection, object_grasp_matching, arm_execution]
