# The whole graph of a declutter run: sim, perception, arm and the task node, which ends the graph when done.
# The perception and arm nodes are not `required`: when one dies the task node notices, records the failure and
# exits 1 (which the launcher reports), instead of the graph being torn down under it.
nodes:
  - name: sim_bridge
    executable: sim_bridge
    params: [sim_bridge.yaml]
    parameters: {capture_rate_hz: 0.0, real_time_factor: 0.0, scene: {num_objects: 1}}
  - name: segmentation
    executable: segmentation
    params: [segmentation.yaml]
  - name: grasp_detection
    executable: grasp_detection
    params: [grasp_detection.yaml]
  - name: object_grasp_matching
    executable: object_grasp_matching
    params: [object_grasp_matching.yaml]
  - name: arm_execution
    executable: arm_execution
    params: [arm_execution.yaml]
  - name: declutter
    executable: declutter
    params: [declutter.yaml]
    ends_graph: true
