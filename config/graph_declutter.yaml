# The whole graph of a declutter run: sim, perception, arm and the task node, which ends the graph when done.
# Every node but the task respawns when it dies (the same command line: parameters and remaps); the task waits for
# it, captures again and goes on (docs/declutter.md, "When a node dies"). A node that dies more often than
# max_respawns stays down: the task then records a node failure and exits 1, which the launcher reports.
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
  - name: grasp_detection
    executable: grasp_detection
    params: [grasp_detection.yaml]
    respawn: true
    respawn_delay: 1.0
    max_respawns: 5
  - name: object_grasp_matching
    executable: object_grasp_matching
    params: [object_grasp_matching.yaml]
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
    ends_graph: true
