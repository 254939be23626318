"""The editing state every browser shares: the path and its version, undo, commit rules.

No viser here: the state is plain data and rules, tested without a server.
Stage 1 of the app (after the shared helpers ``_units`` and ``_markup``).
"""
