"""The numerical core of fjr_control: numpy only, no ROS.

Equation numbers refer to the project report NSC 90-2212-E-011-056 as
restated in doc/control-law.md.
"""

from fjr_control.core.basis import FourierBasis, LegendreBasis, make_basis
from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import ControlOutput, FlexibleJointController
from fjr_control.core.coordinates import drift_term, input_gain, linearising_coordinates
from fjr_control.core.errors import DivergenceError, FjrError, InvalidArgumentError, ScenarioError
from fjr_control.core.law import AdaptiveSlidingLaw, LawOutput
from fjr_control.core.pi import PIController
from fjr_control.core.plant import PlantIntegrator, PlantParameters, rk4_step, vector_field
from fjr_control.core.reference import SineReference, SmoothStartReference
from fjr_control.core.surface import integral_surface, proportional_surface, sliding_surface

__all__ = [
    "AdaptiveSlidingLaw",
    "ControlOutput",
    "ControllerConfig",
    "DivergenceError",
    "FjrError",
    "FlexibleJointController",
    "FourierBasis",
    "InvalidArgumentError",
    "LawOutput",
    "LegendreBasis",
    "PIController",
    "PlantIntegrator",
    "PlantParameters",
    "ScenarioError",
    "SineReference",
    "SmoothStartReference",
    "drift_term",
    "input_gain",
    "integral_surface",
    "linearising_coordinates",
    "make_basis",
    "proportional_surface",
    "rk4_step",
    "sliding_surface",
    "vector_field",
]
