"""The 3D view: scene nodes, cameras and framing, highlights, the selection and drag tools.

Stage 5 of the app: reads computed frames, never computes them.
"""
