# The declutter graph with MCIGP's monozone view alignment: monozone_view_alignment replaces grasp_detection and
# object_grasp_matching (it publishes the same /grasps/per_object and /grasps/selected) and moves the camera.
# Every node but the task respawns when it dies, as in graph_declutter.yaml.
nodes:
  - name: sim_bridge
    executable: sim_bridge
    params: [sim_bridge.yaml]
    parameters: {capture_rate_hz: 0.0, real_time_factor: 0.0, scene: {num_objects: 1}}
    respawn: true
    respawn_delay: 1.0
    max_respawns: 5
  - name: segmentation
    executable: segmentation
    params: [segmentation.yaml]
    respawn: true
    respawn_delay: 1.0
    max_respawns: 5
  - name: monozone_view_alignment
    executable: monozone_view_alignment
    params: [monozone_view_alignment.yaml]
    respawn: true
    respawn_delay: 1.0
    max_respawns: 5
  - name: arm_execution
    executable: arm_execution
    params: [arm_execution.yaml]
    respawn: true
    respawn_delay: 1.0
    max_respawns: 5
  - name: declutter
    executable: declutter
    params: [declutter.yaml]
    parameters:
      view_alignment: true
      expected_nodes: [sim_bridge, segmentation, monozone_view_alignment, arm_execution]
    ends_graph: true
