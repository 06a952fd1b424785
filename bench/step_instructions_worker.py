"""bench/step_instructions.py's worker: a closed loop's states to a file, or the first REPLAY of them through a handler.

``generate``: one closed loop of the file's rig (``stamp_jitter`` 50 us) driven by a StateHandler,
each state's CDR written to STATES_FILE. ``replay``: a fresh handler decodes the first REPLAY of
them and calls ``StateHandler.on_state``, as the node's callback does. Run under callgrind with
two REPLAY counts, the difference of the instruction counts is the replay's cost per state alone
(start-up and reading the file are the same in both).

    python bench/step_instructions_worker.py generate CONFIG STATES STATES_FILE
    python bench/step_instructions_worker.py replay CONFIG REPLAY STATES_FILE [MARK...]
    python bench/step_instructions_worker.py answers CONFIG 0 STATES_FILE

``answers``: a digest of every answer to every state of the file (the command, the record's numbers
and the learnt state at the end, as bytes): old and new code must print the same one.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from fjr_control import wire
from fjr_control.core import FlexibleJointController
from fjr_control.core.handler import StateHandler
from fjr_control.parameters import controller_settings
from fjr_control.scenario import load_scenario
from fjr_plant_sim.rig import SimulatedRig

NAMES = (wire.LINK_JOINT, wire.MOTOR_JOINT)


def handler(config: str) -> StateHandler:
    controller_config, settings = controller_settings(load_scenario(config).controller_params)
    built = StateHandler(joints=NAMES)
    built.configure(FlexibleJointController(controller_config), settings, enabled=True)
    built.activate()
    return built


def generate(config: str, states: int, out: Path) -> None:
    scenario = load_scenario(config)
    joints = wire.JointMap(link_joint=NAMES[0], motor_joint=NAMES[1])
    writer = joints.state_writer()
    rig = SimulatedRig(replace(scenario.rig, stamp_jitter=max(scenario.rig.stamp_jitter, 50e-6), seed=1))
    driving, reader, raws = handler(config), wire.JointStateReader(), []
    for _ in range(states):
        y = rig.measure()
        ns = rig.time_ns
        raw = writer.pack(ns // 1_000_000_000, ns % 1_000_000_000, joints.state_values(y, rig.applied_effort))
        raws.append(raw)
        driving.on_state(reader.read(raw))
        rig.advance(driving.last_effort)
    out.write_bytes(pickle.dumps(raws))


def answers(config: str, states: Path) -> str:
    """A digest of every answer to every state of the file (command, record numbers, learnt state), as bytes."""
    raws = pickle.loads(states.read_bytes())  # our own file, written by generate
    replaying, reader = handler(config), wire.JointStateReader()
    digest = hashlib.sha256()
    for raw in raws:
        answer = replaying.on_state(reader.read(raw))
        digest.update(repr((answer.command, answer.y, answer.zero_last)).encode())
        if answer.output is not None:
            digest.update(b"".join(np.asarray(v, dtype=np.float64).tobytes() for v in answer.output))
    controller = replaying.controller
    assert controller is not None
    learnt = [controller.law.w_f, controller.law.w_m, np.array([controller.law.integral_e])]
    if controller.bias is not None:
        learnt.append(controller.bias.w)
    if controller.estimator is not None and controller.estimator.x_hat is not None:
        learnt.append(controller.estimator.x_hat)
    digest.update(b"".join(v.tobytes() for v in learnt))
    return digest.hexdigest()


def replay(config: str, count: int, states: Path, marks: tuple[int, ...] = ()) -> None:
    """The first ``count`` states through a fresh handler; ``os.getppid()`` before each state of ``marks``.

    getppid marks a point in the loop for callgrind (``--dump-before=getppid`` dumps the counts there).
    """
    raws = pickle.loads(states.read_bytes())  # our own file, written by generate
    replaying, reader = handler(config), wire.JointStateReader()
    for k, raw in enumerate(raws[:count]):
        if k in marks:
            os.getppid()
        replaying.on_state(reader.read(raw))
    if count in marks:
        os.getppid()
    if replaying.steps != count:
        raise RuntimeError(f"not every state was a step: {replaying.counters()}")


if __name__ == "__main__":
    mode, config, count, path = sys.argv[1], sys.argv[2], int(sys.argv[3]), Path(sys.argv[4])
    if mode == "answers":
        print(answers(config, path))
    elif mode == "generate":
        generate(config, count, path)
    else:
        replay(config, count, path, tuple(int(v) for v in sys.argv[5:]))
