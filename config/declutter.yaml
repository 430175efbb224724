# Parameters of the declutter node and their defaults, written by scripts/config_files.py from the settings in the
# code (DeclutterNodeConfig; docs/architecture.md). To run with other values, pass a copy of this file or override one
# value (graspseg-launch GRAPH --set declutter.NAME=VALUE).
/**:
  ros__parameters:
    scenario: mid  # named scene (graspseg_ros.tasks.declutter.rules.SCENARIOS) (mid | high | dense | packed | pile)
    scene_type: ""  # layout (pile, packed); '' = the scenario's
    num_objects: 0  # 0 = the scenario's
    split: ""  # object split (train, val, test, novel, all); '' = the scenario's (test)
    object_source: ""  # object set (random_urdfs, primitives, mixed, dir, household, mixed_household); '' = the scenario's (mixed)
    objects_dir: ""  # folder of object URDFs with object_source dir
    robot: panda  # recorded with the results (the sim's and the arm's own robot decide) (panda | ur5)
    seed: 0  # episode i uses seed + i
    max_rest_width_m: 0.0  # > 0: only objects whose narrower side lying flat is at most this wide (what a top-down grasp can hold); 0 = every object of the split
    episodes: 1  # episodes of the run
    reset_scene: true  # a new scene (/sim/reset_scene) before each episode (sim only)
    view_alignment: false  # each attempt asks the view alignment (monozone_view_alignment) to move the camera and detect, instead of the fixed and object views
    extra_views_m: [0.15, 0.0, -0.15, 0.0, 0.0, 0.2, 0.0, -0.2]  # (dx, dy) pairs: world offsets of the camera from its observation pose, looked from in turn when that view shows nothing to grasp; [] = the observation pose only (and no object views)
    start_at_last_grasp_view: true  # an attempt looks first from the view that showed the last attempt's grasp, then from the others in turn
    object_views: 4  # then up to this many views from straight above objects that showed no grasp
    coverage_views: 8  # then up to this many views above the parts of the table no view showed yet (from the camera's footprint, CameraInfo); 0 = none
    object_view_pullbacks_m: [0.05, 0.1, 0.15]  # an object view the arm cannot reach is tried this much nearer the robot's base, in turn
    object_view_spacing_m: 0.08  # an object this close to where the camera already looked gets no view of its own
    place_back: false  # put each object back after the lift (OS / OE mode)
    clear_stuck_hand: true  # an object that stays on the open fingers after every release is taken off the hand by the world (the sim; a person would) and the episode goes on; without it, or in a world that cannot, the episode ends object_in_hand
    max_consecutive_failures: 3  # failed attempts in a row that end an episode (Fast UOIS: 3, VGN: 2)
    planning_failures_end_episode: false  # no_ik / unreachable count towards max_consecutive_failures (they always count as attempts)
    plan_before_execute: true  # the arm plans each grasp before it is sent (nothing moves); one it cannot plan is passed over, not attempted, and the view's next grasp is tried (fixed views; the view aligner keeps its own targets)
    max_plan_checks: 6  # grasps of one view passed over as unplannable before the view counts as showing none
    retry_exclusion_radius_m: 0.03  # a grasp this close (world) to one that failed in the episode is not tried again
    collision_retry_radius_m: 0.1  # a grasp that met something on the way down may be tried again after a success this close to it; 0 = never, .inf = any success
    retry_shift_m: 0.015  # a retry on an object that failed must change what failed: turn the closing axis 30 deg, the approach 15 deg (another view) or move the grasp this far on the object; an object with no such grasp waits for another view; 0 = the same grasp may be tried again
    give_up_after_failures: 3  # an object that failed this many times (planning failures left out) is set aside and reported as given up; 0 = never
    object_match_radius_m: 0.04  # an object seen this close (world) to one seen before is the same object (failures are counted per object)
    object_moved_radius_m: 0.15  # the object of the last failure, if nothing is that close, is the nearest new object within this (it rolled)
    max_attempts: 0  # 0 = 2 x objects + 5
    max_episode_time_s: 1800.0  # wall time of one episode
    use_ground_truth: true  # sim only: count objects on the table / in the bin, name the grasped object (evaluation, never used to decide)
    graspable_width_m: 0.065  # objects left with a narrower footprint count as graspable
    table_region_lower_m: [0.08, -0.62, -0.03]  # world box of 'on the table'
    table_region_upper_m: [0.92, 0.62, 0.6]  # world box of 'on the table'
    bin_region_lower_m: [-0.23, 0.38, -0.25]  # world box of 'in the bin'
    bin_region_upper_m: [0.11, 0.72, 0.0]  # world box of 'in the bin'
    output_dir: runs  # parent folder of the run folder
    run_name: ""  # run folder name; '' = declutter-<UTC time>
    save_images: true  # per-attempt images and the contact sheet
    trigger_capture: true  # call /sim/capture; false = use the camera driver's next depth image
    settle_time_s: 0.5  # after going home before using a free-running camera's image
    align_timeout_s: 120.0  # for one alignment + detection
    move_timeout_s: 60.0  # for one MoveCamera goal (extra and object views)
    perception_timeout_s: 30.0  # from a capture to /grasps/per_object (then: node failure)
    recapture_after_s: 6.0  # without an answer before the capture is repeated (a lost frame)
    selection_timeout_s: 2.0  # from /grasps/per_object to /grasps/selected
    execution_timeout_s: 180.0  # for one ExecuteGrasp goal
    service_timeout_s: 30.0  # for go-home, capture and a plan-only grasp goal
    reset_timeout_s: 300.0  # for a scene reset (a 100-object pile settles slowly)
    startup_timeout_s: 90.0  # to wait for expected_nodes before the first episode
    node_restart_timeout_s: 60.0  # for a node that died to come back (the launcher respawns it) before the task gives up on it (node failure)
    expected_nodes: [sim_bridge, segmentation, grasp_detection, object_grasp_matching, arm_execution]  # nodes the task needs (named when one is gone)
    exit_when_done: true  # exit when every episode is done (code 0; 1 after a node failure)
