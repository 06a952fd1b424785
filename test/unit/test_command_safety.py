"""Property-style: whatever the state, gains and limits, the command is finite and within the limit."""

import math

import numpy as np
import pytest

from fjr_control.core import ControllerConfig, FlexibleJointController, InvalidArgumentError, PlantParameters
from fjr_control.core.errors import EstimateBoundError, ImplausibleStateError

CASES = 1200


def random_config(rng):
    return ControllerConfig(
        control_mode=str(rng.choice(["asmc", "pi"], p=[0.8, 0.2])),
        lambda_=float(10 ** rng.uniform(-1, 4)),
        eta=float(10 ** rng.uniform(-1, 5)),
        basis_type=str(rng.choice(["fourier", "legendre"])),
        basis_count=int(rng.integers(1, 40)),
        basis_period=float(10 ** rng.uniform(-2, 1)),
        gamma_f=float(rng.choice([0.0, 10 ** rng.uniform(-6, 12)])),
        gamma_m=float(rng.choice([0.0, 10 ** rng.uniform(-15, 3)])),
        robust_gain=float(rng.choice([0.0, 10 ** rng.uniform(-3, 12)])),
        boundary_layer=float(10 ** rng.uniform(-6, 6)),
        surface=str(rng.choice(["proportional", "integral"])),
        effort_limit=float(10 ** rng.uniform(-3, 6)),
        m_hat_floor=float(10 ** rng.uniform(-6, -0.1)),
        model_feedforward=bool(rng.integers(0, 2)),
        reference_ramp_time=float(rng.choice([0.0, rng.uniform(0.01, 2.0)])),
        nominal=PlantParameters().scaled(
            mass=float(rng.uniform(0.3, 3)),
            stiffness=float(rng.uniform(0.3, 3)),
            link_inertia=float(rng.uniform(0.3, 3)),
        ),
    )


@pytest.mark.parametrize("seed", range(4))
def test_command_is_finite_and_within_the_limit(seed):
    rng = np.random.default_rng(seed)
    answered = refused = 0
    for _ in range(CASES // 4):
        config = random_config(rng)
        controller = FlexibleJointController(config)
        stamp = float(rng.uniform(0, 1e9))
        for _ in range(int(rng.integers(1, 30))):
            scale = 10 ** rng.uniform(-3, 3)
            x = rng.normal(0.0, scale, size=4)
            stamp += float(10 ** rng.uniform(-5, -1))
            try:
                out = controller.step(x, stamp, u_applied=float(rng.normal(0, config.effort_limit)))
            except (ImplausibleStateError, EstimateBoundError):
                refused += 1  # no command at all: safe by construction
                continue
            answered += 1
            assert math.isfinite(out.u), (config, x)
            assert abs(out.u) <= config.effort_limit
            if config.control_mode == "asmc":
                nominal_m = config.nominal.input_gain
                assert out.m_hat >= config.m_hat_floor * nominal_m * (1 - 1e-12)
    # Most random states are inside the envelope, so the property speaks of real commands.
    assert answered > refused, (answered, refused)


def test_a_rejected_step_changes_nothing():
    controller = FlexibleJointController(ControllerConfig(gamma_f=1e3, basis_count=5))
    controller.step(np.array([0.1, 0.0, 0.1, 0.0]), 1.0)
    controller.step(np.array([0.1, 0.0, 0.1, 0.0]), 1.001)
    before = (controller.law.w_f.copy(), controller.law.w_m.copy(), controller.last_t, controller.law.last_u)
    for x, stamp in [
        ([np.nan, 0.0, 0.0, 0.0], 1.002),
        ([0.0, math.inf, 0.0, 0.0], 1.002),
        ([0.0, 0.0, 0.0], 1.002),
        ([0.0] * 4, 1.001),
        ([0.0] * 4, 0.5),
        ([0.0] * 4, math.nan),
    ]:
        with pytest.raises(InvalidArgumentError):
            controller.step(np.array(x), stamp)
        after = (controller.law.w_f, controller.law.w_m, controller.last_t, controller.law.last_u)
        np.testing.assert_array_equal(after[0], before[0])
        np.testing.assert_array_equal(after[1], before[1])
        assert after[2:] == before[2:]
