# Parameters of the monozone_view_alignment node and their defaults, written by scripts/config_files.py from the
# settings in the code (the view_alignment stage, the grasp_detection stage, MonozoneIOConfig, GripperSpec;
# docs/architecture.md). To run with other values, pass a copy of this file or override one value (graspseg-launch
# GRAPH --set monozone_view_alignment.NAME=VALUE).
/**:
  ros__parameters:
    view_alignment:
      method: depth  # view_alignment method: where the camera looks from before the grasp is chosen (MCIGP's monozone alignment) (none | depth | quality | fixed)
      cps: true  # cross-prompted segmentation (false: the single centre prompt's mask only)
      gco: true  # grasp candidate optimisation (equations 8 and 9)
      gco_step_deg: 2.0  # GCO part 1: the candidates' turns are tried in steps of this
      input_rotation_deg: 30.0  # GCO part 2: the input is rotated by this at a time when nothing was found
      max_input_rotations: 3  # GCO part 2 tries at most this many rotated inputs (each a full detection)
      depth_threshold_m: 0.009  # T_d of equation 10: a jaw-side pixel this much nearer than the grasp centre rejects the candidate
      region_grow_threshold_m: 0.01  # CPS: the depth-thresholded dilation keeps pixels within this of the first mask's median depth
      calibration_margin_m: 0.005  # added on each side of the opening after the width refinement
      monozone_size_px: 224  # side of the monozone, the square at the image centre that D-MVA's later moves and Q-MVA search
      depth_moves: 2  # D-MVA: moves to the monozone's minimum depth after the global one (the paper: 2)
      max_moves: 3  # camera moves per request at most
      max_targets: 10  # targets tried per request when one has no grasp (too wide, nothing fits)
      max_retries: 1  # a target handed out again at the same place (its grasp failed) is retried this many times, then avoided until the memory is reset (the next scene)
      target_radius_m: 0.03  # targets closer than this (world, horizontally) are the same object
      table_lower_xy_m: [0.1, -0.6]  # the workspace's lower world x, y: aligned points and the camera stay over the table
      table_upper_xy_m: [0.9, 0.6]  # the workspace's upper world x, y
      table_z_m: 0.0  # world height of the table top
      min_object_height_m: 0.005  # above the table: lower points count as the table
      max_object_height_m: 0.35  # above the table: higher points are not objects
      min_camera_height_m: 0.25  # the camera stays at least this high above the table
      max_camera_height_m: 0.8  # and at most this high
    grasp_detection:
      method: mask_geometry  # grasp_detection method: depth image and instance labels -> grasp candidates in the camera frame (mask_geometry | net)
      instance_order: isolated_first  # order of a frame's instances: isolated ones first (Fast UOIS), each closest to the camera first (isolated_first | closest_to_camera)
      max_instances: 12  # at most this many instances of a frame, in instance_order
      crop_size_px: 224  # side of the square crops the maps are made on
      quality_threshold: 0.3  # least smoothed quality of a grasp
      top_k: 5  # grasps per instance (scene mode: per frame)
      nms_distance_px: 10  # grasps at least this far apart (crop px; full-image px between crops)
      smoothing_sigma_px: 2.0  # Gaussian smoothing of the quality and angle maps before the peaks
      grasp_depth_offset_m: 0.015  # the TCP goes this far below the visible surface
      table_clearance_m: 0.002  # the finger tips stay at least this far above the table fitted under the instance
      depth_window_px: 5  # the surface depth is the median of a square this wide around the centre
      hollow_depth_m: 0.02  # where that surface lies this much deeper than the instance's nearest along the closing line (a cup's inside), the grasp goes under the nearest (the rim) instead; 0: off
      instance_margin: 0.25  # an instance's crop window reaches this share of its longest box side beyond the box on each side (at least crop_size_px wide)
      background: plane  # what replaces everything but the instance: the table plane fitted in the window or the table pixels' median depth (plane | median)
      background_margin_m: 0.02  # without table pixels in the window, the fill lies this far below the instance's deepest pixel
      isolation_px: 5  # an instance with no other one within this is isolated
      collision_check: true  # drop grasps whose open fingers or palm would meet a surface on the way down (turned about their centre first, instance mode)
      search_when_blocked: false  # with collision_check, an instance left without a grasp gets the best of its mask's chords (every 15 degrees) that the hand fits
      clearance:
        finger_segments: 4  # slices of a finger checked, each as thick as its thicker end (the finger flares from its tip to the palm; 1: one slice as thick as the base)
        tolerance_m: 0.004  # surfaces this much above what a part must reach still pass (depth noise)
        grip_depth_m: 0.01  # a finger that lands on something below the TCP stops the hand there: it passes while the tips, that much higher, still reach this far below the target's top between the pads
        landing_grip_fraction: 0.5  # a finger below the TCP passes the depth-noise tolerance only up to this fraction of how deep the tips reach below the target's top (a thin object: a finger on it leaves nothing to grip)
        unseen_blocks: true  # a finger coming down past the image border blocks (what the camera cannot see may be in the way)
      width_margin_m: 0.02  # mask_geometry: objects wider than the hand's opening less this get no grasp, and no turn or chord closes on more
      top_band_m: 0.03  # mask_geometry: an instance whose mask fits nowhere is tried again on its part within this depth of its top (0: off)
      rim_band_m: 0.008  # mask_geometry: then on its part within this depth of its top (a band around a lower inside, as a bowl's or a plate's rim, is closed on across its wall; 0: off)
      cut_lengthwise_width_m: 0.03  # mask_geometry: an object at most this wide that runs into the image border along its length gets no grasp there (its middle is not seen; 0: off)
      weights: ""  # net: the checkpoint, '' = the shipped grasp_net_lite_context.pt, a shipped file name (grasp_net_context.pt, grasp_net_dense.pt, ...; weights/README.md) or a path
      mode: instances  # net: instances: each segmented instance cut out; scene: the whole image (instances | scene)
      scene_mode: centre  # net: scene mode's windows: one crop at the image centre, or tiles over the whole image (centre | tiles)
      refine_width: false  # net, instance mode: a grasp wider than its instance mask's chord along its closing axis gets the chord as its width
      test_time_flips: 1  # net: the net also sees each crop mirrored (2: left-right, 4: and top-bottom), the maps averaged back (1 | 2 | 4)
      threads: 2  # net: torch threads
      precision: auto  # net: auto = bf16 only where the CPU has native bf16 (AVX512-BF16 / AMX), else float32 (auto | bf16 | fp32)
      network_graph: auto  # net: auto = in float32 the crops one by one, the encoder a oneDNN-fused graph (the same maps); eager: the batch at once (auto | fused | eager)
      warmup_runs: 1  # net: runs of the net on a blank crop at start-up
    max_image_pixels: 12582912  # larger images are refused with a warning
    trigger_capture: true  # call /sim/capture for each view; false: take the camera's next frame
    capture_timeout_s: 20.0  # for one capture's depth, pose and instances, retries included
    recapture_after_s: 6.0  # without all of a capture's messages, it is taken again after this (a lost frame)
    move_timeout_s: 60.0  # for one MoveCamera goal
    position_tolerance_m: 0.01  # MoveCamera's position tolerance (a move that ends short only costs alignment accuracy)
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
