"""Cost of a rig's clock and friction in the sim: one 1 kHz plant period with stamp jitter, Coulomb friction, both.

Each line is the median time of a period of ``SimulatedRig.advance`` (the single rig: the sim node and
the offline loop) and of ``BatchRig.advance`` (9 members, fjr tune's batch of one trial), as a ratio
to the same rig without them, timed alternately in the same run (rounds of 2000 periods each, the
spread over the rounds printed). With jitter every interval is new (whole ns): its constants are
two 5 x 5 exponentials per interval, cached.

    .venv/bin/python bench/rig_clock.py [--rounds N]
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numpy as np

from fjr_control.batch.rig import BatchRig
from fjr_plant_sim.rig import RigConfig, SimulatedRig

PERIODS = 2000
BASE = RigConfig(period=1e-3, effort_limit=2.0)
CASES = {
    "jitter 50 us": {"stamp_jitter": 50e-6},
    "motor Coulomb 0.03 N m": {"motor_coulomb": 0.03},
    "jitter + 1 % loss + Coulomb": {"stamp_jitter": 50e-6, "state_loss": 0.01, "motor_coulomb": 0.03},
}


def single(config: RigConfig) -> float:
    rig = SimulatedRig(config)
    u = 0.3 * np.sin(np.arange(PERIODS) * 0.01)
    start = time.perf_counter()
    for k in range(PERIODS):
        rig.advance(float(u[k]))
    return (time.perf_counter() - start) / PERIODS


def batch(config: RigConfig) -> float:
    configs = [replace(config, plant=config.plant.scaled(link_inertia=1.0 + 0.05 * i)) for i in range(9)]
    rig = BatchRig(configs)
    u = 0.3 * np.sin(np.arange(PERIODS) * 0.01)
    start = time.perf_counter()
    for k in range(PERIODS):
        rig.advance(np.full(9, u[k]))
    return (time.perf_counter() - start) / PERIODS


def main(argv: list[str]) -> int:
    rounds = int(argv[argv.index("--rounds") + 1]) if "--rounds" in argv else 5
    for name, kind in (("single rig", single), ("batch of 9", batch)):
        ratios: dict[str, list[float]] = {case: [] for case in CASES}
        base_us = []
        for _ in range(rounds):
            for case, values in CASES.items():
                base = kind(BASE)
                ratios[case].append(kind(replace(BASE, **values)) / base)
                base_us.append(base * 1e6)
        print(f"{name}: a plain period {np.median(base_us):.1f} us (median; {min(base_us):.1f}-{max(base_us):.1f})")
        for case, values in ratios.items():
            print(f"  {case}: x{np.median(values):.2f} (rounds {min(values):.2f}-{max(values):.2f})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
