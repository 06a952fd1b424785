"""What the node's per-message rules (core/handler.py) cost on top of the control step itself.

Alternating rounds in one process: ``StateHandler.on_state`` on decoded states, and the bare
``check_state`` + ``step`` of the same controller on the same states and stamps (those
of a closed-loop run of the scenario, so the law tracks as on a rig). Prints the
median per state of each round and their ratio.

    .venv/bin/python bench/handler_overhead.py [SCENARIO.yaml] [--states N] [--rounds R]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from fjr_control import wire
from fjr_control.closed_loop import run_closed_loop
from fjr_control.core import FlexibleJointController
from fjr_control.core.handler import StateHandler
from fjr_control.parameters import controller_settings
from fjr_control.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / "config" / "realtime_1khz.yaml"
NAMES = (wire.LINK_JOINT, wire.MOTOR_JOINT)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default=str(CONFIG))
    parser.add_argument("--states", type=int, default=3000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    config, settings = controller_settings(scenario.controller_params)
    # The states of a closed-loop run of this controller (replayed, both rounds step the same run).
    run = run_closed_loop(config, scenario.rig, duration=args.states * scenario.rig.period)
    xs = np.column_stack([run.series[name] for name in ("x1", "x2", "x3", "x4")])[: args.states]
    msgs = [
        wire.JointStateData(0, k * 1_000_000, "", NAMES, (x[0], x[2]), (x[1], x[3]), (0.0, 0.0))
        for k, x in enumerate(xs.tolist())
    ]

    def handler_round() -> list[float]:
        handler = StateHandler(joints=NAMES)
        handler.configure(FlexibleJointController(config), settings, enabled=True)
        handler.activate()
        times = []
        for msg in msgs:
            start = time.perf_counter()
            handler.on_state(msg)
            times.append(time.perf_counter() - start)
        assert handler.steps == len(msgs), handler.counters()  # every state a step, as the bare round
        return times

    def bare_round() -> list[float]:
        controller = FlexibleJointController(config)
        times = []
        for k, msg in enumerate(msgs):
            start = time.perf_counter()
            x = controller.check_state(np.array((msg.position[0], msg.velocity[0], msg.position[1], msg.velocity[1])))
            controller.step(x, k * 1e-3, u_applied=0.0 if k else None)
            times.append(time.perf_counter() - start)
        return times

    print(f"{Path(args.scenario).name}: {args.states} states a round, median per state (us)")
    ratios = []
    for r in range(args.rounds):
        bare = float(np.median(bare_round())) * 1e6
        handled = float(np.median(handler_round())) * 1e6
        ratios.append(handled / bare)
        print(f"round {r}: bare step {bare:7.1f}  handler {handled:7.1f}  ratio {handled / bare:.3f}")
    print(f"ratio median {np.median(ratios):.3f}, range {min(ratios):.3f}-{max(ratios):.3f}")


if __name__ == "__main__":
    main()
