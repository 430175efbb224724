# Sim + segmentation + monozone view alignment + arm: MCIGP step by step through /monozone/align_and_detect.
nodes:
  - name: sim_bridge
    executable: sim_bridge
    params: [sim_bridge.yaml]
    parameters: {capture_rate_hz: 0.0, real_time_factor: 0.0}
    required: true
  - name: segmentation
    executable: segmentation
    params: [segmentation.yaml]
    required: true
  - name: monozone_view_alignment
    executable: monozone_view_alignment
    params: [monozone_view_alignment.yaml]
    required: true
  - name: arm_execution
    executable: arm_execution
    params: [arm_execution.yaml]
    required: true
