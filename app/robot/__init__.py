"""The robot side of the app: Live mode, who holds control, the robot's last known pose.

No viser here. Stage 3 of the app: may import ``state`` and ``compute``.
"""
