"""``fjr demo`` in one place: runs.py starts and watches the runs over DDS, report.py analyses them.

For each control mode (the adaptive law, then the PI baseline) runs.py starts
fjr_recorder, fjr_controller and fjr_plant_sim (lockstep) as separate
processes, as ``ros2 run`` would; report.py reads both bags once for the
metrics and the figures and writes metrics.json and report.md.
fjr_control/commands/demo.py is the thin command that parses the arguments.
"""

from fjr_control.demo.runs import DemoError, DemoOptions, RunRecord, run_demo

__all__ = ["DemoError", "DemoOptions", "RunRecord", "run_demo"]
