"""What the view and the robot are shown, computed from an editing snapshot by calling scdm.

The planner cache, the region cache, the whole-path analysis, the planned
motion, playback, the Send verdict and the latest-wins worker. No viser here.
Stage 2 of the app: may import ``state``.
"""
