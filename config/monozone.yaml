# Parameters of the monozone_view_alignment node (nodes/monozone_view_alignment.py declares each with the same default).
/**:
  ros__parameters:
    alignment: depth             # depth (D-MVA: global + depth_moves moves to the minimum depth) | quality (Q-MVA: one
                                 #   move to the grasp net's best quality in the monozone) | none (fixed view)
    monozone_size: 224           # px
    depth_moves: 2               # D-MVA moves inside the monozone after the global one (the paper: 2)
    max_moves: 3
    max_targets: 10              # targets tried per request when one has no grasp (too wide, nothing fits)
    max_retries: 1               # a target handed out again at the same place (its grasp failed) is retried this
                                 #   many times, then avoided until /monozone/reset_memory (the declutter task
                                 #   calls it at each new scene)
    target_radius: 0.03          # m: targets closer than this (world, horizontally) are the same object
    table:                       # the workspace: world x, y (m) the aligned point and the camera stay over
      lower: [0.1, -0.6]
      upper: [0.9, 0.6]
      z: 0.0
    min_object_height: 0.005     # m above the table: lower points count as the table
    max_object_height: 0.35
    min_camera_height: 0.25      # m above the table
    max_camera_height: 0.8
    position_tolerance: 0.01     # m for MoveCamera (a move that ends short only costs alignment accuracy)
    cps: true                    # cross-prompted segmentation (false: the single centre prompt only)
    gco: true                    # grasp candidate optimisation (equations 8 and 9)
    gco_step_deg: 2.0
    input_rotation_deg: 30.0
    depth_threshold: 0.009       # m, T_d of equation 10 (jaw-side depth filter)
    calibration_margin: 0.005    # m added on each side after the width refinement
    method: mask_geometry        # grasp detector on the masked monozone: mask_geometry | net
    weights: ""                  # grasp net weights ('' = shipped); Q-MVA always uses the net's quality map
    max_width: 0.08              # m, the hand's opening
    open_margin: 0.02            # m the arm opens beyond the grasp width
    finger_length: 0.036         # m from the TCP to the palm's underside (pybullet_data's Panda meshes)
    finger_thickness: 0.020      # m, a finger along the closing axis at its tip (pybullet_data's Panda meshes)
    finger_base_thickness: 0.027 # m, the same where it meets the palm (the finger flares upwards)
    finger_width: 0.024          # m, a finger across the closing axis
    palm_length: 0.20            # m, the palm's footprint along the closing axis
    palm_width: 0.048            # m, the palm's footprint across it
    grasp_depth_offset: 0.015    # m below the visible surface for the TCP
    trigger_capture: true        # /sim/capture after each move; false = the camera's next frame
    capture_timeout: 20.0        # s for one capture's depth + pose + instances, retries included
    recapture_after: 6.0         # s without all of a capture's messages before it is taken again (a lost frame)
    move_timeout: 60.0           # s per MoveCamera goal
    threads: 2
    max_image_pixels: 12582912
