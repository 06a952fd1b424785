"""The ROS parameter descriptors carry each spec's range and its rules across parameters (no DDS)."""

from fjr_control.parameters import CONTROLLER_SPECS, SIM_SPECS
from fjr_control.ros.params import descriptor


def by_name(specs, name):
    return next(spec for spec in specs if spec.name == name)


def test_a_rule_across_parameters_is_in_the_descriptor_s_constraints():
    assert descriptor(by_name(CONTROLLER_SPECS, "m_hat_ceiling")).additional_constraints == "> m_hat_floor"
    both = descriptor(by_name(SIM_SPECS, "angle_noise_counts"))
    assert both.additional_constraints == "> 0 needs encoder_counts > 0"
    assert both.floating_point_range[0].from_value == 0.0


def test_choices_and_no_rules_keep_their_constraints():
    assert descriptor(by_name(CONTROLLER_SPECS, "basis_type")).additional_constraints == "one of: fourier, legendre"
    assert descriptor(by_name(CONTROLLER_SPECS, "eta")).additional_constraints == ""
