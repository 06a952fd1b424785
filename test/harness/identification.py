"""The true rigs of the identification tests (away from the nominal defaults), and a rig's clock.

``jittered_excitation_run`` stands in for a rig the sim does not yet model: its sampling intervals
are period + N(0, jitter) (clipped to [0.5, 1.5] periods), each state stamped with its true
sampling time, the physics integrated over each true interval with smoothed Coulomb friction
(core.plant.coulomb_friction), by a classical RK4 of its own (not the identification's
integrator), 4096-count encoders with angle noise before quantisation, a delay of whole states.
"""

from __future__ import annotations

import math

import numpy as np

from fjr_control.analysis.identify import RunSamples
from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.plant import PlantParameters, coulomb_friction

TRUE = PlantParameters().scaled(link_inertia=0.7, stiffness=0.7, rotor_inertia=1.2, mass=1.5)


TRUE_B1 = 2e-5  # N m s/rad


TRUE_B3 = 2e-3  # N m s/rad


# The outside rig of the jitter and Coulomb target: I x1.22, K x0.83, J x1.1, M x1.4.
RIG = PlantParameters().scaled(link_inertia=1.22, stiffness=0.83, rotor_inertia=1.1, mass=1.4)


def truth(plant: PlantParameters = TRUE) -> dict[str, float]:
    return {
        "link_inertia": plant.link_inertia,
        "stiffness": plant.stiffness,
        "rotor_inertia": plant.rotor_inertia,
        "mgl": plant.mass * plant.gravity * plant.com_length,
    }


def _rk4(x, u, h, p, frictions):
    b1, b3, c1, c3 = frictions
    a, ki, kj, j, i = p.gravity_term, p.link_stiffness, p.motor_stiffness, p.rotor_inertia, p.link_inertia

    def f(x1, x2, x3, x4):
        spring = x1 - x3
        return (
            x2,
            -a * math.sin(x1) - ki * spring - (b1 * x2 + coulomb_friction(x2, c1)) / i,
            x4,
            kj * spring + (u - b3 * x4 - coulomb_friction(x4, c3)) / j,
        )

    k1 = f(*x)
    k2 = f(*(xi + 0.5 * h * ki_ for xi, ki_ in zip(x, k1, strict=True)))
    k3 = f(*(xi + 0.5 * h * ki_ for xi, ki_ in zip(x, k2, strict=True)))
    k4 = f(*(xi + h * ki_ for xi, ki_ in zip(x, k3, strict=True)))
    return tuple(
        xi + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4) for xi, a1, a2, a3, a4 in zip(x, k1, k2, k3, k4, strict=True)
    )


def jittered_excitation_run(
    plant: PlantParameters,
    *,
    jitter: float,
    motor_coulomb: float = 0.0,
    link_coulomb: float = 0.0,
    link_friction: float = 0.0,
    motor_friction: float = 0.0,
    angle_noise_counts: float = 0.5,
    encoder_counts: int = 4096,
    delay: int = 1,
    period: float = 1e-3,
    seed: int = 0,
    substeps: int = 8,
) -> RunSamples:
    """An excitation run (the controller's defaults, 2 N m) on that rig, as its bag would give it."""
    rng = np.random.default_rng(seed)
    controller = ControllerConfig(control_mode="excitation", effort_limit=2.0)
    law = FlexibleJointController(controller)
    steps = round((controller.excitation.duration + 1.0) / period) + 1
    intervals = np.clip(period + jitter * rng.standard_normal(steps + delay), 0.5 * period, 1.5 * period)
    q = 2.0 * math.pi / encoder_counts
    frictions = (link_friction, motor_friction, link_coulomb, motor_coulomb)
    x = (0.0, 0.0, 0.0, 0.0)
    t_true, sensed, previous = 0.0, [], None
    t = np.empty(steps)
    y1, y3, u = np.empty(steps), np.empty(steps), np.empty(steps)
    applied = 0.0
    for k in range(steps + delay):
        angles = [q * round((x[i] + q * angle_noise_counts * rng.standard_normal()) / q) for i in (0, 2)]
        velocity = (0.0, 0.0) if previous is None else tuple((a - b) / intervals[k - 1] for a, b in zip(angles, previous))
        previous = angles
        sensed.append((t_true, np.array([angles[0], velocity[0], angles[1], velocity[1]])))
        if k >= delay:  # the state measured `delay` samples ago, answered now, applied over this interval
            stamp, y = sensed[k - delay]
            n = k - delay
            out = law.step(y, stamp, u_applied=applied if n else None)
            t[n], y1[n], y3[n], u[n] = stamp, y[0], y[2], out.u
            applied = out.u
        dt = intervals[k]
        for _ in range(substeps):
            x = _rk4(x, applied, dt / substeps, plant, frictions)
        t_true += dt
    return RunSamples(period=period, t=t - t[0], y1=y1, y3=y3, u=u)
