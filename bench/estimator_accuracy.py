"""What the estimator's jitter series costs in accuracy, against the exact per-interval Kalman filter.

The exact filter computes Phi, Gamma and Q of every stamp interval (a matrix exponential) and runs a
covariance cycle on each; the package's estimator takes the steady step as a series in dt - T
(core/estimator.py). Both run on config/rig_1khz_noisy.yaml (or another file) on a rig whose sampling
intervals are T + N(0, jitter) (clipped to [0.5, 1.5] T): the physics runs over the true interval
and each state carries its true sampling time.

Prints, for each seed:

- open loop, the same measurements into both: the largest and RMS difference of their estimates
  (x1 .. x4), beside the RMS error of the exact filter's estimate against the true state;
- closed loop, each filter in its own controller: the tracking RMS of the link over [6, 8] s.

    .venv/bin/python bench/estimator_accuracy.py [--jitter 5e-5] [--seeds 3] [--file config/rig_1khz_noisy.yaml]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from fjr_control.core import FlexibleJointController, PlantIntegrator
from fjr_control.core.estimator import (
    StateEstimator,
    StepCoefficients,
    discretise,
    fused_rows,
    riccati_step,
)
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

ROOT = Path(__file__).resolve().parents[1]


class ExactEstimator(StateEstimator):
    """The exact per-interval filter: Phi, Gamma, Q of each dt and a covariance cycle every step."""

    def filter_gain(self, dt: float) -> tuple[StepCoefficients, np.ndarray, bool]:
        phi, gamma = discretise(self._a, self._inputs, dt)
        _, gain, covariance = riccati_step(self.covariance, phi, self.process_noise(dt), self.r)
        return StepCoefficients(fused_rows(phi, gamma, gain).tolist(), None, None, 0.0), covariance, False


def controller_of(config, *, exact: bool) -> FlexibleJointController:
    controller = FlexibleJointController(config)
    if exact:
        controller.estimator = ExactEstimator(config.estimator, config.nominal, friction=config.friction)
    return controller


def run(path: Path, *, jitter: float, seed: int, exact: bool, duration: float = 8.0):
    """Closed loop on the jittered rig: (tracking RMS over [6, 8] s, measurements, torques, stamps, true states)."""
    scenario = load_scenario(path)
    rig_config = scenario.rig
    period = rig_config.period
    rig = SimulatedRig(rig_config)
    controller = controller_of(scenario.controller, exact=exact)
    rng = np.random.default_rng(seed)
    steps = round(duration / period)
    # The true intervals, on a 0.1 us grid so that a few hundred integrators serve the run.
    intervals = np.round(np.clip(period + rng.normal(0.0, jitter, steps), 0.5 * period, 1.5 * period), 7)
    integrators: dict[float, PlantIntegrator] = {}
    times = [0.0]
    true_states, measured, torques, stamps, errors = [], [], [], [], []
    delay = rig_config.delay_periods
    for k in range(steps):
        x = rig.measure()
        # The state is that of delay periods ago, stamped with its true sampling time.
        stamp = times[k - delay] if k >= delay else (k - delay) * period
        out = controller.step(x, stamp, u_applied=rig.applied_effort if k else None)
        measured.append(x)
        torques.append(rig.applied_effort)
        stamps.append(stamp)
        true_states.append((times[k], rig.x.copy()))
        if 6.0 <= times[k] <= 8.0:
            errors.append(rig.x[0] - controller.reference_at(times[k]))
        dt = float(intervals[k])
        integrator = integrators.get(dt)
        if integrator is None:
            integrator = integrators[dt] = PlantIntegrator(
                rig_config.plant,
                period=dt,
                max_step=rig_config.max_step,
                link_friction=rig_config.link_friction,
                motor_friction=rig_config.motor_friction,
            )
        integrator.params = rig.plant
        rig.integrator = integrator
        rig.advance(out.u)
        times.append(times[-1] + dt)
    rms = float(np.sqrt(np.mean(np.square(errors))))
    return rms, measured, torques, stamps, [x for _, x in true_states]


def open_loop(path: Path, measured, torques, stamps, true_states, *, delay: int):
    """(max |difference|, RMS difference) of the two estimates on the same inputs; the exact one's RMS error."""
    config = load_scenario(path).controller
    series = StateEstimator(config.estimator, config.nominal, friction=config.friction)
    exact = ExactEstimator(config.estimator, config.nominal, friction=config.friction)
    difference, error = [], []
    last = None
    for k, (x, stamp) in enumerate(zip(measured, stamps, strict=True)):
        dt = 0.0 if last is None else stamp - last
        last = stamp
        estimates = []
        for estimator in (series, exact):
            proposal = estimator.propose(x, dt, u_applied=torques[k] if k else None)
            estimator.commit(proposal, u_command=torques[k + 1] if k + 1 < len(torques) else 0.0)
            estimates.append(proposal.x_hat)
        if k > 1000:
            difference.append(estimates[0] - estimates[1])
            # The estimate is of the state at its measurement time: delay steps before the rig's now.
            if k >= delay:
                error.append(estimates[1] - true_states[k - delay] if delay else estimates[1] - true_states[k])
    d = np.array(difference)
    return np.max(np.abs(d), axis=0), np.sqrt(np.mean(d * d, axis=0)), np.sqrt(np.mean(np.square(error), axis=0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path, default=ROOT / "config" / "rig_1khz_noisy.yaml")
    parser.add_argument("--jitter", type=float, default=5e-5)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    delay = load_scenario(args.file).rig.delay_periods
    np.set_printoptions(precision=3)
    print(f"{args.file.name}, stamp jitter {args.jitter * 1e6:g} us")
    for seed in range(args.seeds):
        rms_series, measured, torques, stamps, true_states = run(args.file, jitter=args.jitter, seed=seed, exact=False)
        rms_exact = run(args.file, jitter=args.jitter, seed=seed, exact=True)[0]
        largest, rms, error = open_loop(args.file, measured, torques, stamps, true_states, delay=delay)
        print(f"seed {seed}: tracking RMS [6, 8] s: series {rms_series:.4e} rad, exact {rms_exact:.4e} rad")
        print(f"  estimate difference max {largest}, RMS {rms} (x1, x2, x3, x4: rad, rad/s)")
        print(f"  the exact filter's RMS error against the true state: {error}")


if __name__ == "__main__":
    main()
