"""Cost of one controller step (basis_count = 300) and one plant period, against bare numpy.

The baseline is the arithmetic a step cannot avoid: two length-300 dot
products (f_hat, m_hat) and two axpy updates (w_f, w_m), timed in the same
run. Prints microseconds per call and the ratios.

    .venv/bin/python bench/core_step.py
"""

from __future__ import annotations

import timeit

import numpy as np

from fjr_control.core import ControllerConfig, FlexibleJointController, PlantIntegrator, PlantParameters

REPEAT = 7


def best_us(stmt, number):
    return min(timeit.repeat(stmt, number=number, repeat=REPEAT)) / number * 1e6


def bare_us(n: int) -> float:
    """The arithmetic a step of n basis functions cannot avoid: 2 dot products, 2 axpy."""
    rng = np.random.default_rng(0)
    b, w_f, w_m = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)

    def bare():
        f_hat = w_f @ b
        m_hat = w_m @ b
        w_f.__iadd__(1e-6 * b)
        w_m.__iadd__(1e-6 * b)
        return f_hat, m_hat

    return best_us(bare, 20000)


def step_us(n: int) -> float:
    controller = FlexibleJointController(ControllerConfig(basis_count=n, gamma_f=1e3, gamma_m=1e-9))
    x = np.array([0.1, 0.0, 0.1, 0.0])
    state = {"t": 0.0}

    def step():
        state["t"] += 1e-4
        controller.step(x, state["t"])

    return best_us(step, 5000)


def main() -> None:
    x = np.array([0.1, 0.0, 0.1, 0.0])
    integrator_1 = PlantIntegrator(PlantParameters(), period=1e-4)
    integrator_10 = PlantIntegrator(PlantParameters(), period=1e-3)
    print(f"{'what':46s} {'us/call':>9s} {'x bare':>8s}")
    for n in (300, 31):
        baseline = bare_us(n)
        for name, us in (
            (f"bare numpy: 2 dot + 2 axpy (n={n})", baseline),
            (f"controller step (asmc, fourier, n={n})", step_us(n)),
        ):
            print(f"{name:46s} {us:9.2f} {us / baseline:8.1f}")
    # The plant's baseline is the n=300 bare work, as before: both timed in this run.
    baseline = bare_us(300)
    for name, us in (
        ("plant period 0.1 ms (4 RK4 sub-steps)", best_us(lambda: integrator_1.advance(x, 0.1), 5000)),
        ("plant period 1 ms (40 RK4 sub-steps)", best_us(lambda: integrator_10.advance(x, 0.1), 500)),
    ):
        print(f"{name:46s} {us:9.2f} {us / baseline:8.1f}")


if __name__ == "__main__":
    main()
