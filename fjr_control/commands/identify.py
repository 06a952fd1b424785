"""``fjr identify``: the nominal model of a rig from one recorded excitation run.

    fjr identify BAG [--json] [--output FILE.yaml] [--scenario TWIN.yaml] [--window T0 T1] [--plot FILE.png]

reads ``joint_states`` (both angles) and ``joint_commands`` from BAG, fits
I, K, J, M g L and the viscous and Coulomb frictions of eq. (5)
(analysis/identify.py) and prints each with its standard deviation, the
delay found and the fit residual. ``--output`` writes the controller's
nominal model, frictions included, as a ROS parameter file
(``fjr_controller: ros__parameters:``) for ``--params-file``.
``--scenario`` writes a complete scenario, a digital twin: that nominal
model for the controller, and the same model as the sim's plant with the
period, delay, encoder resolution, noise, stamp jitter and state loss the
bag shows, and a third section, ``fjr_identify``, with the std of each
identified value (``NAME_std``) that ``fjr tune`` widens its perturbed
plants by (no node has that name: ``ros2 run --params-file`` skips it).
M g L maps to ``mass`` with ``com_length`` and ``gravity`` at their defaults
(0.02 m, 9.81 m/s^2): the law and its coordinates (7)-(8) use only the
product M g L. A bag that cannot identify ends with one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from fjr_control.analysis.bagdata import read_joint_states, read_run
from fjr_control.analysis.identify import (
    PARAMETERS,
    UNITS,
    Identification,
    RigMeasurements,
    identify,
    rig_measurements,
    samples_from_bag,
)
from fjr_control.commands.analyze import json_safe
from fjr_control.commands.joints import add_joint_options, joint_options
from fjr_control.core.errors import FjrError, InvalidArgumentError
from fjr_control.core.plant import PlantParameters
from fjr_control.core.spec import ParamSpec
from fjr_control.parameters import CONTROLLER_SPECS, SIM_SPECS
from fjr_control.scenario import MODEL_STD_NAMES, MODEL_STD_NODE, STD_SUFFIX
from fjr_control.wire import CONTROLLER_STATE, JOINT_COMMANDS, JOINT_STATES

_DEFAULT = PlantParameters()
FRICTIONS = ("link_friction", "motor_friction", "link_coulomb", "motor_coulomb")
TWIN_DURATION = 8.0  # s, the sim's duration in a written twin: the shipped rig scenarios' run


def nominal_parameters(result: Identification) -> dict[str, float]:
    """The controller's nominal-model parameters (PLANT_SPECS names) from an identification."""
    values = {name: result.estimates[name].value for name in ("link_inertia", "stiffness", "rotor_inertia")}
    values["mass"] = result.mgl / (_DEFAULT.gravity * _DEFAULT.com_length)
    values["com_length"] = _DEFAULT.com_length
    values["gravity"] = _DEFAULT.gravity
    return values


def friction_parameters(result: Identification) -> dict[str, float]:
    """The four frictions, at least 0 (an estimate of a friction the rig lacks may come out just below)."""
    return {name: max(0.0, result.estimates[name].value) for name in FRICTIONS}


def yaml_value(value: object) -> str:
    """A parameter value as ROS 2's YAML reads it: a float always with a mantissa dot (2e-05 is a string)."""
    if isinstance(value, float):
        text = repr(value)
        mantissa, e, exponent = text.partition("e")
        return f"{mantissa}.0e{exponent}" if e and "." not in mantissa else text
    return str(value)


def _declared(names: dict[str, float], node_specs: tuple[ParamSpec, ...]) -> tuple[dict[str, float], list[str]]:
    """The values whose names the node declares, and comment lines for the others (it would refuse them)."""
    known = {spec.name for spec in node_specs}
    declared = {name: value for name, value in names.items() if name in known}
    others = [
        f"    # {name}: {yaml_value(value)}  (not a parameter here)"
        for name, value in names.items()
        if name not in known
    ]
    return declared, others


def _header(result: Identification, bag: Path, what: str) -> list[str]:
    e = result.estimates
    friction = ", ".join(f"{name} {e[name].value:.4g} +- {e[name].std:.2g} {UNITS[name]}" for name in FRICTIONS)
    return [
        f"# {what} identified by `fjr identify` from {bag}",
        f"# ({result.samples} states, {result.duration:.3g} s, delay {result.delay_periods} periods,"
        f" residual {result.residual_rms:.3g} rad).",
        f"# M g L = {result.mgl:.6g} N m is written as mass with com_length and gravity at their defaults:",
        "# the law uses only the product. Frictions as identified (a negative one is written as 0):",
        f"#   {friction}",
    ]


def _controller_lines(result: Identification) -> list[str]:
    declared, comments = _declared(nominal_parameters(result) | friction_parameters(result), CONTROLLER_SPECS)
    lines = ["fjr_controller:", "  ros__parameters:"]
    return lines + [f"    {name}: {yaml_value(value)}" for name, value in declared.items()] + comments


def parameter_file(result: Identification, bag: Path) -> str:
    """The text of a ``--params-file`` with the identified nominal model, frictions included."""
    lines = _header(result, bag, "Nominal model")
    lines.append("# Use after the scenario's file: --params-file SCENARIO.yaml --params-file THIS.yaml")
    return "\n".join(lines + _controller_lines(result)) + "\n"


def model_stds(result: Identification) -> dict[str, float]:
    """The std of each value the twin writes, by its parameter name (``MODEL_STD_NAMES``), in its unit.

    ``mass`` is M g L's std over g L at their defaults, as the value is (``nominal_parameters``).
    """
    stds = {name: result.estimates[name].std for name in MODEL_STD_NAMES if name != "mass"}
    stds["mass"] = result.estimates["mgl"].std / (_DEFAULT.gravity * _DEFAULT.com_length)
    return {name: stds[name] for name in MODEL_STD_NAMES}


def twin_sim_parameters(result: Identification, rig: RigMeasurements) -> dict[str, Any]:
    """The sim section of a twin: the identified plant with the bag's period, delay, encoder, noise, jitter, loss."""
    plant = nominal_parameters(result)
    values: dict[str, Any] = {
        "mode": "lockstep",
        "period": rig.period,
        "duration": TWIN_DURATION,
        "command_timeout": 0.0,
        "encoder_counts": rig.encoder_counts,
        "velocity_source": "difference",
        "delay_periods": result.delay_periods,
        "seed": 0,
    }
    if rig.encoder_counts > 0:
        values["angle_noise_counts"] = rig.angle_noise_counts
    else:
        values["noise_std"] = rig.noise_std
    values |= {"stamp_jitter": rig.stamp_jitter, "state_loss": rig.state_loss}
    return values | plant | friction_parameters(result)


def scenario_file(result: Identification, rig: RigMeasurements, bag: Path) -> str:
    """The text of a complete scenario: the identified model as the controller's nominal and as the sim's plant."""
    lines = _header(result, bag, "Digital twin")
    lines += [
        f"# Measured in the bag: period {rig.period:.6g} s (median interval), stamp jitter {rig.stamp_jitter:.3g} s,"
        f" {100 * rig.state_loss:.3g} % of the states lost, {rig.encoder_counts} counts a turn,",
        f"# angle noise {rig.angle_noise_counts:.3g} counts ({rig.noise_std:.3g} rad) beside quantisation."
        " Not in the bag: velocity_source (difference assumed),",
        "# effort_limit (the sim's default: set your motor's). The controller section is the nominal model",
        "# only: put your gains before it, e.g. --params-file SCENARIO.yaml --params-file THIS.yaml.",
    ]
    lines += _controller_lines(result)
    declared, comments = _declared(twin_sim_parameters(result, rig), SIM_SPECS)
    lines += ["", "fjr_plant_sim:", "  ros__parameters:"]
    lines += [f"    {name}: {yaml_value(value)}" for name, value in declared.items()] + comments
    lines += [
        "",
        "# The identification's std of each value above, in its unit: fjr tune widens its perturbed plants by",
        "# them (doc/identification.md). No node has this name, so ros2 run --params-file skips the section.",
        f"{MODEL_STD_NODE}:",
        "  ros__parameters:",
    ]
    lines += [f"    {name}{STD_SUFFIX}: {yaml_value(float(std))}" for name, std in model_stds(result).items()]
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text)
    except OSError as exc:
        raise FjrError(f"cannot write {path}: {exc.strerror or exc}") from exc


def format_result(result: Identification) -> str:
    rows = [f"{'parameter':<16}{'value':>14}{'std':>12}{'std %':>8}  unit"]
    for name in PARAMETERS:
        e = result.estimates[name]
        rel = 100.0 * e.std / abs(e.value) if e.value else math.inf
        rel_text = f"{rel:8.2f}" if name in PARAMETERS[:4] else f"{'':>8}"
        rows.append(f"{name:<16}{e.value:>14.6g}{e.std:>12.3g}{rel_text}  {UNITS[name]}")
    rows.append(
        f"delay {result.delay_periods} periods; output-error residual {result.residual_rms:.3g} rad RMS "
        f"({100.0 * result.fit_ratio:.3g} % of the motion); {result.samples} states over {result.duration:.3g} s"
    )
    return "\n".join(rows)


def write_figure(result: Identification, path: Path) -> Path:
    """Measured against simulated angles (each fitted segment from its own start) and their difference."""
    # matplotlib is imported only when a figure is asked for.
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    s = result.series
    fig = plt.figure(figsize=(9, 9))
    grid = fig.add_gridspec(4, 1)
    axes = [fig.add_subplot(grid[0])]
    axes += [fig.add_subplot(grid[i], sharex=axes[0]) for i in (1, 2)]
    zoom = fig.add_subplot(grid[3])
    for ax, name, label in ((axes[0], "y1", "link angle x1"), (axes[1], "y3", "motor angle x3")):
        ax.plot(s["t"], s[name], ".", ms=1.5, color="0.4", label="measured")
        ax.plot(s["t"], s[name + "_sim"], "-", lw=0.7, color="tab:red", label="simulated (identified model)")
        ax.set_ylabel(f"{label} (rad)")
        ax.legend(loc="upper right", fontsize=8)
    axes[2].plot(s["t"], s["y1"] - s["y1_sim"], lw=0.6, label="link")
    axes[2].plot(s["t"], s["y3"] - s["y3_sim"], lw=0.6, label="motor")
    axes[2].set_ylabel("measured - simulated (rad)")
    axes[2].set_xlabel("t (s since the first state)")
    axes[2].legend(loc="upper right", fontsize=8)
    # A zoom where the spring deflects most: the fast mode that fixes K, I and J.
    centre = float(s["t"][int(np.argmax(np.abs(s["y1"] - s["y3"])))])
    near = np.abs(s["t"] - centre) <= 0.1
    zoom.plot(s["t"][near], s["y1"][near] - s["y3"][near], ".", ms=2.5, color="0.4", label="measured")
    zoom.plot(s["t"][near], s["y1_sim"][near] - s["y3_sim"][near], "-", lw=0.9, color="tab:red", label="simulated")
    zoom.set_ylabel("x1 - x3 (rad)")
    zoom.set_xlabel("t (s), zoom at the largest spring deflection")
    zoom.legend(loc="upper right", fontsize=8)
    fig.suptitle("fjr identify: measured against simulated response")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise FjrError(f"cannot write {path}: {exc.strerror or exc}") from exc
    finally:
        plt.close(fig)
    return path


def _identify(args: argparse.Namespace) -> int:
    window = tuple(args.window) if args.window else None
    if window is not None and not (math.isfinite(window[0]) and math.isfinite(window[1]) and window[0] < window[1]):
        raise InvalidArgumentError(f"--window needs finite T0 < T1, got {window[0]:g} {window[1]:g}")
    joints = joint_options(args)
    states = read_joint_states(args.bag, **joints)
    topics = (JOINT_STATES, JOINT_COMMANDS, CONTROLLER_STATE)
    run = read_run(args.bag, topics=topics, **joints) if states is not None else None
    samples = samples_from_bag(states, run, window=window)
    result = identify(samples)
    if args.output:
        _write(args.output, parameter_file(result, args.bag))
    if args.scenario:
        _write(args.scenario, scenario_file(result, rig_measurements(samples, result), args.bag))
    if args.plot:
        write_figure(result, args.plot)
    if args.json:
        out: dict[str, object] = dict(result.as_dict())
        out["fit"] = {
            "delay_periods": result.delay_periods,
            "residual_rms": result.residual_rms,
            "fit_ratio": result.fit_ratio,
            "samples": result.samples,
            "duration": result.duration,
        }
        print(json.dumps(json_safe(out), allow_nan=False))
    else:
        print(format_result(result))
        for path in (args.output, args.scenario, args.plot):
            if path:
                print(f"wrote {path}")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    cmd = subparsers.add_parser("identify", help="the nominal model (I, K, J, M g L) from a recorded excitation run")
    cmd.add_argument("bag", type=Path, help="rosbag2 folder with joint_states and joint_commands")
    cmd.add_argument("--json", action="store_true", help="print one JSON object: {name: {value, std}} in SI units")
    cmd.add_argument(
        "--output", type=Path, metavar="FILE.yaml", help="write the nominal model (frictions too) as a --params-file"
    )
    cmd.add_argument(
        "--scenario",
        type=Path,
        metavar="FILE.yaml",
        help="write a digital twin: the model as the controller's nominal and as the sim's plant, with the bag's "
        "period, delay, encoder, noise, jitter and loss",
    )
    cmd.add_argument(
        "--window", type=float, nargs=2, metavar=("T0", "T1"), help="use [T0, T1], s since the first state"
    )
    cmd.add_argument("--plot", type=Path, metavar="FILE.png", help="figure of measured against simulated angles")
    add_joint_options(cmd)
    cmd.set_defaults(handler=_identify)
