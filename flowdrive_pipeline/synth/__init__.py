"""`flowdrive synth` and `flowdrive synth-followups`: a procedural world written in NAVSIM's
on-disk layout.

Subpackages by concern, each importing only those before it (tests/test_layers.py):
`map` (roads, junctions, signals, the nuPlan map layers) -> `traffic` (the 10 Hz simulation:
pedestrians, vehicles, the expert ego, scenarios) -> `sensors` (camera and LiDAR rigs and
renderers) -> `output` (log pickles, scenario tags, synthetic scene pickles, previews). The
modules here drive them as stages: `stage` / `command` (synth), `generate` (one log end to end),
`followups` / `followups_command` (synth-followups).
"""
