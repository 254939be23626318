"""The control panel's tabs: status and editing, plots, problems, the log and the device.

Stage 6 of the app: panels read the state and send it commands.
"""
