"""Cost of one controller step (basis_count = 300 and 31) and one plant period, against bare numpy.

The baseline is the arithmetic of the filed target: two length-n dot products (f_hat, m_hat) and
two axpy updates (w_f, w_m), timed in the same run. Two more lines say where the floor lies
(doc/benchmarks.md):

- "floor": every numpy call a step of the law makes and cannot avoid, with no Python around it:
  b(t) (np.empty, k theta, cos, sin, the scale: 5 calls), b^T b, the two axpy (2 calls each),
  f_hat and m_hat (2 dots), the two norms of the estimate bounds (2 dots), the copy of x and the
  three small arrays of the output (yd, z, e): 18 calls.
- the plant's cost per sub-step and per period, from the 0.1 ms (1 sub-step) and 1 ms
  (4 sub-steps) periods of its integrating-factor RK4 (core/plant.py): a period is its
  sub-steps' Python float arithmetic. ``--rk4`` adds the classical RK4 at 25 us it replaced
  (40 sub-steps a 1 ms period, ``rk4_step`` unrolled on floats), timed in the same run.

Prints microseconds per call and the ratios. ``--pieces`` prints instead where one step's time
goes (each piece of the step timed alone on a warmed controller).

    .venv/bin/python bench/core_step.py [--pieces] [--rk4]
"""

from __future__ import annotations

import math
import sys
import timeit
from collections.abc import Callable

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


def floor_us(n: int) -> float:
    """The 18 numpy calls of a step (module docstring), back to back."""
    rng = np.random.default_rng(0)
    w_f, w_m = rng.normal(size=n), rng.normal(size=n)
    k = np.arange(1, n // 2 + 1, dtype=np.float64)
    k_theta = np.empty(n // 2)
    sin_count = (n - 1) // 2
    x = np.array([0.1, 0.0, 0.1, 0.0])
    four, five = [0.1, 0.2, 0.3, 0.4], [0.1, 0.2, 0.3, 0.4, 0.5]

    def floor():
        b = np.empty(n)
        np.multiply(k, 0.3, out=k_theta)
        np.cos(k_theta, out=b[1::2])
        np.sin(k_theta[:sin_count], out=b[2::2])
        np.multiply(b[1:], 0.7, out=b[1:])
        bb = b @ b
        new_f = w_f + 1e-6 * b
        new_m = w_m + 1e-9 * b
        f_hat, m_hat = new_f @ b, new_m @ b
        bounds = new_f @ new_f, new_m @ new_m
        outputs = np.array(x), np.array(five), np.array(four), np.array(four)
        return bb, f_hat, m_hat, bounds, outputs

    return best_us(floor, 20000)


def stepping(n: int) -> tuple[FlexibleJointController, np.ndarray, dict[str, float], Callable[[], None]]:
    """The benchmarked controller (asmc, fourier, n terms), its state x, its clock and one step of it."""
    controller = FlexibleJointController(ControllerConfig(basis_count=n, gamma_f=1e3, gamma_m=1e-9))
    x = np.array([0.1, 0.0, 0.1, 0.0])
    state = {"t": 0.0}

    def step() -> None:
        state["t"] += 1e-4
        controller.step(x, state["t"])

    return controller, x, state, step


def step_us(n: int) -> float:
    return best_us(stepping(n)[3], 5000)


def pieces(n: int) -> None:
    """Each piece of one step (asmc, fourier, n terms) timed alone, best of 7."""
    controller, x, state, step = stepping(n)
    for _ in range(100):
        step()
    checked = controller.check_state(x)

    def step_checked():
        state["t"] += 1e-4
        controller.step(checked, state["t"])

    law, bias, reference = controller.law, controller.bias, controller.reference
    assert bias is not None and reference is not None
    e = [0.01, 0.02, 0.03, 0.04]
    b = law.basis.evaluate(0.3)
    k = law.kernel_step(e, 1.0, 0.3, 1e-4, f_offset=0.0, u_prev=0.0, adapt=True)
    for name, stmt in (
        ("step (x unchecked: check_state inside)", step),
        ("step of a checked state (the node's path)", step_checked),
        ("  check_state", lambda: controller.check_state(x)),
        ("  reference.derivative_values", lambda: reference.derivative_values(0.3)),
        (
            "  law.kernel_step (all of the law)",
            lambda: law.kernel_step(e, 1.0, 0.3, 1e-4, f_offset=0.0, u_prev=0.0, adapt=True),
        ),
        ("    basis.evaluate_unchecked", lambda: law.basis.evaluate_unchecked(0.3)),
        ("    b @ b", lambda: float(b @ b)),
        (
            "  bounds.check",
            lambda: controller.bounds.check(w_f=k.w_f, w_m=k.w_m, integral_term=1e-9, period=2.0, w_3=None, xi=None),
        ),
        ("  np.count_nonzero(bias.w)", lambda: np.count_nonzero(bias.w)),
        ("  np.array(yd), np.array(e)", lambda: (np.array([*e, 1.0]), np.array(e))),
    ):
        print(f"{name:52s} {best_us(stmt, 5000):9.2f}")


REPORT_RIG = PlantParameters()


def classical_rk4_period(x: np.ndarray, u: float, period: float) -> np.ndarray:
    """The plant's period before the integrating-factor integrator: classical RK4 of (5) at 25 us on floats."""
    p = REPORT_RIG
    minus_a, k, c, b = -p.gravity_term, p.link_stiffness, p.motor_stiffness, u / p.rotor_inertia
    d_1 = d_3 = 0.0  # its friction terms, as it had them
    substeps = math.ceil(period / 2.5e-5 - 1e-9)
    h = period / substeps
    half_h, sixth_h = 0.5 * h, h / 6.0
    x1, x2, x3, x4 = x.tolist()
    sin = math.sin
    for _ in range(substeps):
        d2, d4 = minus_a * sin(x1) - k * (x1 - x3) - d_1 * x2, c * (x1 - x3) + b - d_3 * x4
        y1, y2, y3, y4 = x1 + half_h * x2, x2 + half_h * d2, x3 + half_h * x4, x4 + half_h * d4
        e2, e4 = minus_a * sin(y1) - k * (y1 - y3) - d_1 * y2, c * (y1 - y3) + b - d_3 * y4
        e1, e3 = y2, y4
        y1, y2, y3, y4 = x1 + half_h * e1, x2 + half_h * e2, x3 + half_h * e3, x4 + half_h * e4
        f2, f4 = minus_a * sin(y1) - k * (y1 - y3) - d_1 * y2, c * (y1 - y3) + b - d_3 * y4
        f1, f3 = y2, y4
        y1, y2, y3, y4 = x1 + h * f1, x2 + h * f2, x3 + h * f3, x4 + h * f4
        g2, g4 = minus_a * sin(y1) - k * (y1 - y3) - d_1 * y2, c * (y1 - y3) + b - d_3 * y4
        x1 += sixth_h * (x2 + 2.0 * e1 + 2.0 * f1 + y2)
        x2 += sixth_h * (d2 + 2.0 * e2 + 2.0 * f2 + g2)
        x3 += sixth_h * (x4 + 2.0 * e3 + 2.0 * f3 + y4)
        x4 += sixth_h * (d4 + 2.0 * e4 + 2.0 * f4 + g4)
    return np.array([x1, x2, x3, x4])


def main() -> None:
    if "--pieces" in sys.argv[1:]:
        for n in (300, 31):
            print(f"n = {n}: us")
            pieces(n)
        return
    x = np.array([0.1, 0.0, 0.1, 0.0])
    integrator_1 = PlantIntegrator(PlantParameters(), period=1e-4)
    integrator_10 = PlantIntegrator(PlantParameters(), period=1e-3)
    print(f"{'what':52s} {'us/call':>9s} {'x bare':>8s}")
    for n in (300, 31):
        baseline = bare_us(n)
        for name, us in (
            (f"bare numpy: 2 dot + 2 axpy (n={n})", baseline),
            (f"floor: the numpy calls a step cannot avoid (n={n})", floor_us(n)),
            (f"controller step (asmc, fourier, n={n})", step_us(n)),
        ):
            print(f"{name:52s} {us:9.2f} {us / baseline:8.1f}")
    # The plant's baseline is the n=300 bare work, as before: both timed in this run.
    baseline = bare_us(300)
    period_1 = best_us(lambda: integrator_1.advance(x, 0.1), 5000)
    period_10 = best_us(lambda: integrator_10.advance(x, 0.1), 500)
    per_substep = (period_10 - period_1) / (integrator_10.substeps - integrator_1.substeps)
    fixed = period_1 - integrator_1.substeps * per_substep
    rows = [
        (f"plant period 0.1 ms ({integrator_1.substeps} sub-step)", period_1),
        (f"plant period 1 ms ({integrator_10.substeps} sub-steps)", period_10),
        ("plant: one sub-step (from the two periods)", per_substep),
        ("plant: a period's fixed cost (checks, the array)", fixed),
    ]
    if "--rk4" in sys.argv[1:]:
        rows += [
            ("classical RK4 at 25 us, 0.1 ms (4 sub-steps)", best_us(lambda: classical_rk4_period(x, 0.1, 1e-4), 5000)),
            ("classical RK4 at 25 us, 1 ms (40 sub-steps)", best_us(lambda: classical_rk4_period(x, 0.1, 1e-3), 500)),
        ]
    for name, us in rows:
        print(f"{name:52s} {us:9.2f} {us / baseline:8.1f}")
    assert math.isfinite(per_substep)


if __name__ == "__main__":
    main()
