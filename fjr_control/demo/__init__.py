"""``fjr demo`` in one place: the runs, the DDS check, the analysis and the report.

By default both runs (the adaptive law and the PI baseline) are written by the
offline closed loop (offline.py: fjr_control/closed_loop.py into a bag as
fjr_recorder writes one), side by side in two processes, and a short lockstep
run of each over DDS through the three node processes (runs.py) is compared
with their first steps (check.py). With ``--dds`` the whole runs go over DDS.
report.py reads both bags once for the metrics and the figures and writes
metrics.json and report.md. fjr_control/commands/demo.py is the thin command
that parses the arguments. This package module imports nothing: the command
reads its defaults without loading rclpy.
"""

DDS_CHECK = 0.3
"""s of each run that the default demo also runs over DDS and compares with the offline loop."""
