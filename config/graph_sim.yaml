# The simulation graph on its own: what `make demo` starts until the declutter run exists.
nodes:
  - name: sim_bridge
    executable: sim_bridge
    params: [sim_bridge.yaml]
    required: true
