# Sim bridge + segmentation: the perception half of the declutter graph.
nodes:
  - name: sim_bridge
    executable: sim_bridge
    params: [sim_bridge.yaml]
    required: true
  - name: segmentation
    executable: segmentation
    params: [segmentation.yaml]
    required: true
