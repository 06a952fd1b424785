"""The true rig of the identification tests (away from the nominal defaults)."""

from __future__ import annotations

from fjr_control.core.plant import PlantParameters

TRUE = PlantParameters().scaled(link_inertia=0.7, stiffness=0.7, rotor_inertia=1.2, mass=1.5)


TRUE_B1 = 2e-5  # N m s/rad


TRUE_B3 = 2e-3  # N m s/rad


def truth():
    return {
        "link_inertia": TRUE.link_inertia,
        "stiffness": TRUE.stiffness,
        "rotor_inertia": TRUE.rotor_inertia,
        "mgl": TRUE.mass * TRUE.gravity * TRUE.com_length,
    }
