# Parameters of grasp_detection and object_grasp_matching (each node reads its own keys).
grasp_detection:
  ros__parameters:
    # method: mask_geometry (model-free: jaws across the narrow side of each instance mask, at its middle;
    #   docs/grasping.md) | net (the grasp net, weights below). mask_geometry is the default: its pipeline
    #   takes two thirds of the net's time per frame (103 against 153 ms in one run) and its selected grasps
    #   held as often (57 against 56 of 60 held-out scenes, docs/benchmarks.md); it needs instances (mode scene
    #   falls back to instances with an error).
    method: mask_geometry
    weights: ""                  # net only; '' = the shipped weights/grasp_net_lite_context.pt (weights/README.md):
                                 #   the small net that also sees the neighbours' depth and the image border,
                                 #   95.3 % top-1 at 7.3 ms per crop;
                                 #   grasp_net_context.pt: the larger net with context, 95.6 %, 2.4x its time;
                                 #   grasp_net_dense.pt: the larger net without context (94.9 %);
                                 #   grasp_net.pt: that net before its fine-tuning on dense labels;
                                 #   grasp_net_lite.pt, grasp_net_lite_dense.pt: the small net without context
                                 #   (the second distilled from grasp_net_dense.pt, 92.3 % top-1)
    mode: instances              # instances (each segmented instance cut out) | scene (whole image, net only)
    instance_order: isolated_first  # isolated_first | closest_to_camera
    max_instances: 12
    crop_size: 224               # px of the instance crops (fed to the net)
    quality_threshold: 0.3
    top_k: 5                     # grasps per instance
    nms_distance_px: 10
    grasp_depth_offset: 0.015    # m below the visible surface for the TCP
    max_width: 0.08              # m, the gripper's largest opening (Panda hand)
    width_margin: 0.015          # m, mask_geometry: objects wider than max_width - width_margin get no grasp, and
                                 #   no turn or chord closes on more (the arm opens to width + 0.02 m, at most
                                 #   max_width: >= 7.5 mm beside each side, which the clearance check tests)
    top_band: 0.03               # m, mask_geometry: an instance whose mask fits nowhere is tried again on the part
                                 #   within this depth of its top (a tilted view adds side faces to the mask; 0: off)
    collision_check: true        # drop grasps whose open fingers / palm would meet a surface on the way down
    search_when_blocked: true    # with collision_check, an instance left without a grasp gets the best of its
                                 #   mask's chords (every 15 degrees) that the open gripper fits down to
    refine_width: true           # net only, mode instances: a grasp wider than its instance mask's chord along its
                                 #   closing axis gets the chord as its width (the net's width is an estimate;
                                 #   the arm still opens open_margin beyond it); false: the net's width as it is
    open_margin: 0.02            # m the arm opens beyond the grasp width (arm.yaml pick.open_margin)
    finger_length: 0.036         # m from the TCP up to the palm's underside (pybullet_data's Panda meshes)
    finger_thickness: 0.020      # m, a finger along the closing axis at its tip (pybullet_data's Panda meshes)
    finger_base_thickness: 0.027 # m, the same where it meets the palm (the finger flares upwards)
    finger_width: 0.024          # m, a finger across the closing axis
    palm_length: 0.20            # m, the palm's footprint along the closing axis
    palm_width: 0.048            # m, the palm's footprint across it
    test_time_flips: 1           # net only: 1 | 2: the net also sees each crop mirrored left-right and the maps are
                                 #   averaged back (2x the net's time) | 4: + mirrored top-bottom and turned 180 deg
    threads: 2
    precision: auto              # auto (bf16 where the CPU has native bf16: AVX512-BF16 / AMX; else fp32) | bf16 | fp32
    network_graph: auto          # net only: auto: in float32 the crops one by one, the net's encoder a oneDNN-fused
                                 #   graph (15-20 % faster per crop, the same maps; docs/grasping.md) | fused | eager
                                 #   (the batch at once)
    max_image_pixels: 12582912
    publish_overlay: true
