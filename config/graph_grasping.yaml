# Sim + perception: segmentation, grasp detection, object-grasp matching.
nodes:
  - name: sim_bridge
    executable: sim_bridge
    params: [sim_bridge.yaml]
    required: true
  - name: segmentation
    executable: segmentation
    params: [segmentation.yaml]
    required: true
  - name: grasp_detection
    executable: grasp_detection
    params: [grasp_detection.yaml]
    required: true
  - name: object_grasp_matching
    executable: object_grasp_matching
    params: [object_grasp_matching.yaml]
    required: true
