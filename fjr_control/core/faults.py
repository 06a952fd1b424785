"""The controller's fault taxonomy and the levels of its diagnostics (doc/interfaces.md, "Diagnostics").

Each fault has a counter of the same name on ``diagnostics``. The input
status is ERROR while a fault of ``ERROR_FAULTS`` came in the last period
(the controller itself failed, not its input) or while a watchdog keeps it
disarmed, WARN while other faults came, else OK.
"""

from __future__ import annotations

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels

FAULTS = (
    "bad_state",  # not decodable, a joint missing, wrong lengths, non-finite, refused by the step
    "stale_stamp",  # behind the last stamp: skipped
    "repeated_stamp",  # the last stamp again: the last command again
    "restarts",  # a stamp jump or gap, or a third stale stamp in a row: t = 0 again
    "non_finite_command",  # the law gave NaN or inf: zero effort
    "implausible_state",  # outside the envelope of core/safety.py
    "estimate_bound",  # the estimates would pass their bound: zero effort, restarted
    "step_error",  # the control step raised: zero effort
    "callback_error",  # a callback of the node raised (rclpy's own included)
)
ERROR_FAULTS = frozenset(("estimate_bound", "step_error", "callback_error"))
