"""MCIGP (Li and Chong): monozone view alignment and instance-specific grasp detection (docs/monozone.md).

`aligner` the alignment loop over a camera I/O protocol; `alignment` its geometry (workspace, minimum depth, camera
moves, Q-MVA's quality target); `isgd` instance-specific grasp detection, built from `cross_prompt` (CPS),
`grasp_optimisation` (GCO) and `sampling` (depth filter, shallowest grasp, width refinement); `targets` the target
memory and avoidance; `debug_image` the debug panels; `config` the settings; `methods` the ``view_alignment``
registrations; `checks` the shared input checks.
"""
