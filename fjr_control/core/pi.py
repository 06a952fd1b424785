"""The report's PI baseline (section 4): P = 2.0, I = 0.001 on the link-angle error."""

from __future__ import annotations

import math

from fjr_control.core.config import ControllerConfig
from fjr_control.core.spec import check_value
from fjr_control.core.validation import finite_scalar, non_negative


class PIController:
    """u = -(kp e + ki int(e) dt), e = y - yd (rad), clipped to +-effort_limit (N m).

    A public class that is also built outside a ControllerConfig, so its three
    values are checked here, against the ranges ControllerConfig declares for
    ``pi_kp``, ``pi_ki`` and ``effort_limit`` (a negative or NaN limit would
    command a constant or NaN torque).
    """

    def __init__(self, *, kp: float = 2.0, ki: float = 0.001, effort_limit: float = 1.0e6) -> None:
        self.kp = float(check_value(ControllerConfig, "pi_kp", kp))
        self.ki = float(check_value(ControllerConfig, "pi_ki", ki))
        self.effort_limit = float(check_value(ControllerConfig, "effort_limit", effort_limit))
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.last_raw = 0.0

    def propose(self, error: float, dt: float) -> tuple[float, float, float]:
        """(u, raw, integral) of ``step`` without changing the controller; ``commit`` applies it."""
        error = finite_scalar("error", error)
        integral = self.integral + error * non_negative("dt", dt)
        raw = -(self.kp * error + self.ki * integral)
        if not math.isfinite(raw):
            return 0.0, raw, integral
        return max(-self.effort_limit, min(self.effort_limit, raw)), raw, integral

    def commit(self, proposal: tuple[float, float, float]) -> float:
        """Apply a step of ``propose``; return its clipped torque (N m)."""
        u, self.last_raw, self.integral = proposal
        return u

    def step(self, error: float, dt: float) -> float:
        """Integrate the error over dt (s), return the clipped torque (N m)."""
        return self.commit(self.propose(error, dt))
