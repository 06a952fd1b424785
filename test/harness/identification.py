"""The true rigs of the identification tests (away from the nominal defaults), and a rig's clock and friction."""

from __future__ import annotations

from fjr_control.core.plant import PlantParameters
from fjr_plant_sim.rig import RigConfig

TRUE = PlantParameters().scaled(link_inertia=0.7, stiffness=0.7, rotor_inertia=1.2, mass=1.5)


TRUE_B1 = 2e-5  # N m s/rad


TRUE_B3 = 2e-3  # N m s/rad


# An outside rig: I x1.22, K x0.83, J x1.1, M x1.4 of the defaults.
RIG = PlantParameters().scaled(link_inertia=1.22, stiffness=0.83, rotor_inertia=1.1, mass=1.4)
MOTOR_COULOMB = 0.02  # N m, 1 % of the motor's 2 N m
STAMP_JITTER = 50e-6  # s


def truth(plant: PlantParameters = TRUE) -> dict[str, float]:
    return {
        "link_inertia": plant.link_inertia,
        "stiffness": plant.stiffness,
        "rotor_inertia": plant.rotor_inertia,
        "mgl": plant.mass * plant.gravity * plant.com_length,
    }


def real_rig(
    *, seed: int, stamp_jitter: float = STAMP_JITTER, motor_coulomb: float = MOTOR_COULOMB, **extra
) -> RigConfig:
    """The outside rig at 1 kHz as the sim has it: 2 N m, 4096 counts, 0.5 count of angle noise, differenced
    velocities, one period of delay, stamp jitter and Coulomb friction on the motor."""
    return RigConfig(
        period=1e-3,
        plant=RIG,
        effort_limit=2.0,
        encoder_counts=4096,
        angle_noise_counts=0.5,
        velocity_source="difference",
        delay_periods=1,
        seed=seed,
        stamp_jitter=stamp_jitter,
        motor_coulomb=motor_coulomb,
        **extra,
    )
