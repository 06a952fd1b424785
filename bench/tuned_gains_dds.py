"""The tuned setting over DDS: each 1 kHz rig file in lockstep, controller with PARAMS on top, against offline.

For each config/rig_1khz*.yaml: fjr_plant_sim on the file (the true rig), fjr_controller on the file
with PARAMS.yaml on top (two ``--params-file``, as a user runs it), fjr_recorder recording; then the
RMS of the true tracking error over the last 2 s of 8 s from the bag (the ground truth's x1 against
the controller's yd at the same stamp, as test_rig_dds.py), next to the same run offline
(``run_closed_loop`` of the file with PARAMS on top), twice: as the offline loop starts, and started
as the lockstep sim starts. The sim first rests the rig ``delay_periods`` at zero effort
(fjr_plant_sim/sequencing.preroll) so that its first state is the one measured at t = 0; the offline
loop does not, so with a delay its rig runs one period later against the reference (a load step, a
periodic load, the noise samples all shift by a period), which is all that separates the two.

    .venv/bin/python bench/tuned_gains_dds.py [PARAMS.yaml]   (default config/overlays/rig_1khz_tuned.yaml)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from fjr_control.analysis.bagdata import read_run
from fjr_control.closed_loop import run_closed_loop
from fjr_control.commands.tune import overlay
from fjr_control.scenario import Scenario, load_scenario
from fjr_control.supervisor import find_executable
from fjr_plant_sim.rig import SimulatedRig
from fjr_plant_sim.sequencing import preroll

CONFIG = Path(__file__).resolve().parents[1] / "config"
SCENARIOS = ("rig_1khz.yaml", "rig_1khz_model_error.yaml", "rig_1khz_periodic_load.yaml", "rig_1khz_noisy.yaml")
WINDOW = 2.0  # s, the last of the run


def true_rms_from_bag(bag: Path, duration: float) -> tuple[float, int]:
    """RMS of truth x1 - yd at the controller's stamps in the last WINDOW s; the samples used."""
    run = read_run(bag)
    assert run.state is not None and run.truth is not None, f"{bag}: no controller records or no ground truth"
    state_ns, truth_ns = run.state.stamp_ns, run.truth.stamp_ns
    x1 = dict(zip(truth_ns.tolist(), np.asarray(run.truth.get("x1")).tolist(), strict=True))
    t, yd = np.asarray(run.state.get("t")), np.asarray(run.state.get("yd"))
    keep = [i for i, ns in enumerate(state_ns.tolist()) if t[i] >= duration - WINDOW and ns in x1]
    e = np.array([x1[state_ns[i]] - yd[i] for i in keep])
    return float(np.sqrt(np.mean(e**2))), len(keep)


def offline_rms(scenario: Scenario, *, as_the_sim: bool) -> float:
    """RMS of the offline run's true error over the last WINDOW s; ``as_the_sim``: after the sim's preroll."""
    rig = SimulatedRig(scenario.rig)
    if as_the_sim:
        preroll(rig)
    run = run_closed_loop(scenario.controller, scenario.rig, duration=scenario.duration, rig=rig)
    return run.rms("e", scenario.duration - WINDOW, scenario.duration)


def run_over_dds(rig: Path, params: Path, bag: Path, env: dict[str, str]) -> None:
    def start(name: str, *args: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            [str(find_executable(name)), "--ros-args", *args],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )

    recorder = start("fjr_recorder", "-p", f"output:={bag}")
    controller = start("fjr_controller", "--params-file", str(rig), "--params-file", str(params))
    try:
        # The first state goes out once the controller and the recorder read joint_states.
        sim = subprocess.run(
            [str(find_executable("fjr_plant_sim")), "--ros-args", "--params-file", str(rig),
             "-p", "start_subscribers:=2"],
            env=env, capture_output=True, text=True, timeout=600, check=False,
        )  # fmt: skip
        if sim.returncode != 0:
            raise RuntimeError(f"fjr_plant_sim failed on {rig.name}: {sim.stderr[-2000:]}")
    finally:
        for process in (controller, recorder):  # the recorder drains what was delivered, then closes
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()


def main(params: Path) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(70 + os.getpid() % 10), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    print(f"true RMS error over the last {WINDOW:g} s, each rig file with {params} on top")
    print("| scenario | offline [rad] | offline, started as the sim [rad] | over DDS [rad] | DDS / offline | samples |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory(prefix="fjr-tuned-dds-") as tmp:
        for name in SCENARIOS:
            scenario = overlay(load_scenario(CONFIG / name), params)
            rms_offline = offline_rms(scenario, as_the_sim=False)
            rms_as_sim = offline_rms(scenario, as_the_sim=True)
            bag = Path(tmp) / name.removesuffix(".yaml")
            run_over_dds(CONFIG / name, params, bag, env)
            rms_dds, samples = true_rms_from_bag(bag, scenario.duration)
            print(
                f"| {name} | {rms_offline:.4g} | {rms_as_sim:.4g} | {rms_dds:.4g} | {rms_dds / rms_offline:.3f} "
                f"| {samples} |"
            )


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else CONFIG / "overlays" / "rig_1khz_tuned.yaml")
