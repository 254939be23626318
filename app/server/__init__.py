"""The web server around viser: the Origin check, the input guard and every private viser use.

``viser_compat`` is the only module that touches viser's private API; it checks
each hook when it installs it and refuses to run when one does not take.
Stage 4 of the app: may import the stages before it.
"""
