"""bench/step_instructions.py's worker: a closed loop's states, then the first REPLAY of them through a fresh handler.

The states come from one closed loop of the file's rig (``stamp_jitter`` 50 us) with a StateHandler
driving it; the replay decodes each state's CDR and calls ``StateHandler.on_state``, as the node's
callback does. Run twice under callgrind with two REPLAY counts, the difference of the instruction
counts is the replay's cost per state alone (the start-up and the closed loop are the same in both).

    python bench/step_instructions_worker.py CONFIG STATES REPLAY
"""

from __future__ import annotations

import sys
from dataclasses import replace

from fjr_control import wire
from fjr_control.core import FlexibleJointController
from fjr_control.core.handler import StateHandler
from fjr_control.parameters import controller_settings
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig


def main(config: str, states: int, replay: int) -> None:
    scenario = load_scenario(config)
    controller_config, settings = controller_settings(scenario.controller_params)
    names = (wire.LINK_JOINT, wire.MOTOR_JOINT)
    joints = wire.JointMap(link_joint=names[0], motor_joint=names[1])
    writer = joints.state_writer()

    def handler() -> StateHandler:
        built = StateHandler(joints=names)
        built.configure(FlexibleJointController(controller_config), settings, enabled=True)
        built.activate()
        return built

    rig = SimulatedRig(replace(scenario.rig, stamp_jitter=max(scenario.rig.stamp_jitter, 50e-6), seed=1))
    driving, reader, raws = handler(), wire.JointStateReader(), []
    for _ in range(states):
        y = rig.measure()
        ns = rig.time_ns
        raw = writer.pack(ns // 1_000_000_000, ns % 1_000_000_000, joints.state_values(y, rig.applied_effort))
        raws.append(raw)
        driving.on_state(reader.read(raw))
        rig.advance(driving.last_effort)
    replaying, reader = handler(), wire.JointStateReader()
    for raw in raws[:replay]:
        replaying.on_state(reader.read(raw))
    if replaying.steps != replay:
        raise RuntimeError(f"not every state was a step: {replaying.counters()}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
