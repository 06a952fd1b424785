r"""The friction of the controller's nominal model: viscous and smoothed Coulomb, on the link and the motor.

Eq. (5) with friction torques :math:`\tau_1(x_2)` on the link and :math:`\tau_3(x_4)` on the motor:

.. math::

    x_2' = -a \sin x_1 - k (x_1 - x_3) - \tau_1(x_2) / I,\qquad
    x_4' = c (x_1 - x_3) + (u - \tau_3(x_4)) / J,

    \tau_1(v) = b_1 v + c_1 \tanh(v / v_s),\qquad \tau_3(v) = b_3 v + c_3 \tanh(v / v_s),

a = M g L / I, k = K / I, c = K / J, v_s = ``COULOMB_VELOCITY`` of core/plant.py (the rig's
smoothing: the package has one Coulomb function, ``coulomb_friction``). The coordinates of
(7)-(8) that keep the chain of integrators exact with friction (core/coordinates.py) need the
link's friction acceleration :math:`\varphi(x_2) = \tau_1(x_2) / I` and its first two
derivatives, and the motor's torque :math:`\tau_3(x_4)`.

All four values default to 0, and a model without friction takes the frictionless formulas
unchanged (``NominalFriction.any`` is False).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fjr_control.core.plant import COULOMB_VELOCITY, coulomb_friction
from fjr_control.core.spec import check_fields, param


@dataclass(frozen=True, kw_only=True)
class NominalFriction:
    """Friction of the controller's nominal model (read-only ROS parameters, like the model's)."""

    link_friction: float = param(
        0.0,
        "viscous friction b1 on the link in the controller's nominal model (torque -b1 x2); 0 = none",
        "N m s/rad",
        low=0.0,
        read_only=True,
    )
    motor_friction: float = param(
        0.0,
        "viscous friction b3 on the motor in the controller's nominal model (torque -b3 x4); 0 = none",
        "N m s/rad",
        low=0.0,
        read_only=True,
    )
    link_coulomb: float = param(
        0.0,
        "Coulomb friction c1 on the link in the controller's nominal model (torque -c1 tanh(x2 / v_s), "
        f"v_s = {COULOMB_VELOCITY:g} rad/s); 0 = none",
        "N m",
        low=0.0,
        read_only=True,
    )
    motor_coulomb: float = param(
        0.0,
        "Coulomb friction c3 on the motor in the controller's nominal model (torque -c3 tanh(x4 / v_s), "
        f"v_s = {COULOMB_VELOCITY:g} rad/s); 0 = none",
        "N m",
        low=0.0,
        read_only=True,
    )

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def any(self) -> bool:
        """Whether any friction is modelled (False: the frictionless formulas, bit for bit)."""
        return bool(self.link_friction or self.motor_friction or self.link_coulomb or self.motor_coulomb)

    def link_torque(self, velocity: Any) -> Any:
        """tau_1(x2) = b1 x2 + c1 tanh(x2 / v_s), N m (floats, arrays or complex numbers)."""
        return self.link_friction * velocity + coulomb_friction(velocity, self.link_coulomb)

    def motor_torque(self, velocity: Any) -> Any:
        """tau_3(x4) = b3 x4 + c3 tanh(x4 / v_s), N m."""
        return self.motor_friction * velocity + coulomb_friction(velocity, self.motor_coulomb)

    def link_acceleration_terms(self, velocity: Any, link_inertia: float) -> tuple[Any, Any, Any]:
        r"""(phi, phi', phi'') of the link's friction acceleration phi(x2) = tau_1(x2) / I.

        .. math::

            \varphi = (b_1 v + c_1 t) / I,\quad \varphi' = (b_1 + c_1 (1 - t^2) / v_s) / I,\quad
            \varphi'' = -2 c_1 t (1 - t^2) / (v_s^2 I),\qquad t = \tanh(v / v_s)
        """
        t = coulomb_friction(velocity, 1.0)
        sech2 = 1.0 - t * t
        c = self.link_coulomb
        phi = self.link_torque(velocity) / link_inertia
        phi_1 = (self.link_friction + c * sech2 / COULOMB_VELOCITY) / link_inertia
        phi_2 = -2.0 * c * t * sech2 / (COULOMB_VELOCITY * COULOMB_VELOCITY * link_inertia)
        return phi, phi_1, phi_2
