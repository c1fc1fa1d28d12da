"""FlowDrive pipeline: NAVSIM-layout data, energy-field targets, the FlowDrive planner and EPDMS."""

__version__ = "0.1.0"
