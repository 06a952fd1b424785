"""``fjr demo`` in one place: the runs, the DDS check, the analysis and the report.

By default both runs (the adaptive law and the PI baseline) are written by the
offline closed loop (offline.py: fjr_control/closed_loop.py into a bag as
fjr_recorder writes one), side by side in two processes, and a short lockstep
run over DDS through the three node processes (runs.py) is compared
with their first steps (check.py). With ``--dds`` the whole runs go over DDS.
report.py reads both bags once for the metrics and the figures and writes
metrics.json and report.md. fjr_control/commands/demo.py is the thin command
that parses the arguments. This package module imports nothing: the command
reads its defaults without loading rclpy.
"""

DDS_CHECK = 0.3
"""s of the checked runs that the default demo also runs over DDS and compares with the offline loop."""
DDS_CHECK_MODES = ("asmc",)
"""The runs checked over DDS by default: the adaptive law's (its learnt state carries any difference on)."""
MODES = ("asmc", "pi")
"""The demo's two runs: the adaptive sliding law and the PI baseline."""
