# Sim bridge + arm execution: what the pick tests and the declutter run build on.
nodes:
  - name: sim_bridge
    executable: sim_bridge
    params: [sim_bridge.yaml]
    required: true
  - name: arm_execution
    executable: arm_execution
    params: [arm_execution.yaml]
    required: true
