"""The declutter task: `episode` (the loop) over the I/O protocols of `io`, `views` (where the camera looks from),
`failures` (grasps not tried again), `rules` (scenarios, regions, stop rules), `config` (`DeclutterConfig`),
`records` / `tables` / `figures` / `report` (records, metrics and the run folder), `launched` (a run through the
launched graph) and `demo` (``make demo``)."""
