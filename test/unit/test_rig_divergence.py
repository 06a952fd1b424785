"""A simulated rig stops on the one divergence rule (core/safety.py), in the sim node and offline alike."""

import numpy as np
import pytest

from fjr_control.closed_loop import _advance_diverged
from fjr_control.core.errors import DivergenceError
from fjr_control.core.safety import DIVERGENCE_LIMIT
from fjr_plant_sim.rig import RigConfig, SimulatedRig


def test_a_finite_state_past_the_limit_is_diverged_and_a_sane_one_is_not():
    rig = SimulatedRig(RigConfig(period=1e-3, initial_state=(0.1, 0.0, 0.1, 0.0)))
    assert rig.advance_checked(0.5) is None
    assert rig.step_index == 1
    # Far past the limit but finite: the sim node used to run on here, where the offline loop stopped.
    rig.x = np.array([2.0 * DIVERGENCE_LIMIT, 0.0, 2.0 * DIVERGENCE_LIMIT, 0.0])
    why = rig.advance_checked(0.0)
    assert why == f"|x| > {DIVERGENCE_LIMIT:g}"
    assert np.isfinite(rig.x).all() and rig.step_index == 2


def test_the_offline_loop_raises_or_reports_the_same_reason():
    for raising in (False, True):
        rig = SimulatedRig(RigConfig(period=1e-3))
        rig.x = np.array([0.0, 0.0, 3.0 * DIVERGENCE_LIMIT, 0.0])
        if raising:
            with pytest.raises(DivergenceError, match=r"^diverged at t = 0.001 s: \|x\| > 1e\+06$"):
                _advance_diverged(rig, 0.0, raise_on_divergence=True)
        else:
            assert _advance_diverged(rig, 0.0, raise_on_divergence=False)
