"""The demo's second half: analyse both bags, write the figures, metrics.json and report.md.

``write_demo`` is the whole job of ``fjr demo`` (the runs of runs.py, then this);
fjr_control/commands/demo.py only parses its arguments.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from fjr_control.analysis.bagdata import read_run
from fjr_control.analysis.estimate import EstimateSeries, estimate_series
from fjr_control.analysis.metrics import CONVERGED_FROM, Series, compute_metrics, series
from fjr_control.analysis.run_report import json_safe
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.demo import DDS_CHECK, DDS_CHECK_MODES, MODES
from fjr_control.demo.check import dds_check_line
from fjr_control.demo.offline import not_modelled
from fjr_control.demo.runs import DemoOptions, RunRecord, run_demo, run_offline_and_check
from fjr_control.parameters import joint_map
from fjr_control.scenario import Scenario, load_scenario
from fjr_control.supervisor import find_executable


def default_scenario() -> Path:
    """config/paper.yaml as installed (share/fjr_control/config), else the checkout's."""
    installed = find_executable("fjr").parents[2] / "share" / "fjr_control" / "config" / "paper.yaml"
    return installed if installed.is_file() else Path("config/paper.yaml")


def _fmt(value: float | None, unit: str, digits: str = ".3g") -> str:
    return "n/a" if value is None else f"{value:{digits}} {unit}"


def _how(duration: float, period: float, checked: dict[str, int] | None) -> str:
    """How the runs were made: over DDS (``checked`` None), or by the offline loop with the DDS check."""
    if checked is None:
        return (
            f"Lockstep over DDS, control period {period * 1e3:g} ms, {duration:g} s of simulated time per run; "
            "recorded by fjr_recorder and analysed by `fjr analyze`."
        )
    return (
        f"Lockstep, control period {period * 1e3:g} ms, {duration:g} s of simulated time per run, by the offline "
        "closed loop (fjr_control/closed_loop.py: the sim's rig and the controller's law in one process, the "
        "loop the three nodes run over DDS), written into a bag as fjr_recorder records one and analysed by "
        f"`fjr analyze`. {dds_check_line(checked)}: the first steps of the run also went through fjr_plant_sim, "
        "fjr_controller and fjr_recorder as separate processes over DDS, and every field of every recorded "
        "message was compared (bags in dds-check/). `fjr demo --dds` runs the whole experiment over DDS."
    )


def _report(
    metrics: dict[str, Any], records: list[RunRecord], duration: float, period: float, checked: dict[str, int] | None
) -> str:
    adaptive, pi = metrics.get("asmc"), metrics.get("pi")
    lines = [
        "# fjr demo: the report's experiment over ROS 2",
        "",
        _how(duration, period, checked) + " The converged window is the run after its "
        f'first {CONVERGED_FROM:g} s, [{CONVERGED_FROM:g}, {duration:g}] s: the "converged" figures are taken '
        "over it, the others over the whole run. `fjr analyze BAG --report DIR` writes the same figures and "
        "a report of any recorded run.",
        "",
        "| | adaptive sliding (FAT) | PI baseline |",
        "|---|---|---|",
    ]
    rows = [
        ("RMS error, converged window", "converged.rms_error", "rad"),
        ("max \\|error\\|, converged window", "converged.max_abs_error", "rad"),
        ("settling time into 0.01 rad", "whole.settling_time", "s"),
        ("error range, whole run", "range", "rad"),
        ("peak effort", "whole.peak_effort", "N m"),
        ("share of clipped steps", "whole.clipped_share", ""),
        ("RMS f_hat - f, converged window", "converged.f_error_rms", "rad/s^4"),
        ("RMS f, converged window", "converged.f_rms", "rad/s^4"),
        ("RMS m_hat - m, converged window", "converged.m_error_rms", "rad/(N m s^4)"),
        ("RMS f_hat - f, whole run", "whole.f_error_rms", "rad/s^4"),
    ]
    for label, key, unit in rows:
        cells = []
        for run in (adaptive, pi):
            if run is None:
                cells.append("not run")
            elif key == "range":
                cells.append(f"{run['error_min']:.3g} .. {run['error_max']:.3g} {unit}")
            else:
                part, name = key.split(".")
                cells.append(_fmt(run[part].get(name), unit).strip())
        lines.append(f"| {label} | {cells[0]} | {cells[1]} |")
    lines += ["", "## Against the report", ""]
    if adaptive is not None and "f_hat_peak" in adaptive:
        settle = adaptive["whole"]["settling_time"]
        lines.append(
            f"- Figure 3 (y converges to yd within about 0.5 s): here the error stays inside 0.01 rad from "
            f"t = {_fmt(settle, 's')} on, and its RMS over the converged window is "
            f"{_fmt(adaptive['converged']['rms_error'], 'rad')}."
        )
        lines.append(
            f"- Figures 4 and 5 (f_hat, m_hat bounded): f_hat peaks at {adaptive['f_hat_peak']:.3g} rad/s^4 "
            f"in the start transient (the report's scale is about 1e9; the figures' upper panels, on a "
            f"symmetric-log axis), then follows f: over the converged window its RMS error is "
            f"{_fmt(adaptive['converged']['f_error_rms'], 'rad/s^4')} against an RMS f of "
            f"{_fmt(adaptive['converged'].get('f_rms'), 'rad/s^4')} (the lower panels, linear). m_hat stays "
            f"within {adaptive['m_hat_min']:.3g} .. {adaptive['m_hat_max']:.3g} (true m = {adaptive['m_true']:.3g})."
        )
        lines.append(
            f"- Effort: {_fmt(adaptive['whole']['peak_effort'], 'N m')} at the peak. The report's gains with an "
            "initial error of -2 pi ask for about 1.7e5 N m at t = 0; its loop had no torque limit and a 0.1 ms "
            "period, and so does this run. No real motor gives that: see config/rig_1khz.yaml for a rig. "
            "Figure 7 shows the command before and after the limit and the share of clipped steps."
        )
    if pi is not None:
        lines.append(
            f"- Figure 6 (PI error swinging over about -7 .. 3 rad): here {pi['error_min']:.3g} .. "
            f"{pi['error_max']:.3g} rad, RMS {_fmt(pi['converged']['rms_error'], 'rad')} over the converged window."
        )
    lines += [
        "",
        "Where the numbers differ from the report, the causes are known: the report's figures come from its rig "
        "(sensor noise, friction, a real motor's limits, an unstated sample period and unstated adaptation gains), "
        "this run from the ideal plant (5) with the report's parameters and the gains of config/paper.yaml; "
        "the adaptive error here is far below what an encoder could resolve.",
        "",
        "## Runs",
        "",
    ]
    for record in records:
        lines.append(
            f"- {record.mode}: {record.wall_time:.1f} s wall; bag `{record.bag}`; {_completeness(metrics, record)}"
        )
    return "\n".join(lines) + "\n"


def _completeness(metrics: dict[str, Any], record: RunRecord) -> str:
    """Whether the bag holds a controller record for every state the sim published (one per answered state)."""
    run = metrics.get(record.mode)
    recorded = None if run is None else run["whole"].get("samples")
    if record.sim_states is None or recorded is None:
        return "states published by the sim: unknown"
    if recorded < record.sim_states:
        return f"INCOMPLETE: {recorded} controller records for {record.sim_states} states the sim published"
    return f"{recorded} controller records for {record.sim_states} states published"


def _analyse(record: RunRecord, duration: float) -> tuple[dict[str, Any], Series, EstimateSeries | None]:
    """The run's metrics for metrics.json and its series for the figures, from one read of the bag."""
    run = read_run(record.bag)
    whole = compute_metrics(run)
    converged = compute_metrics(run, window=(CONVERGED_FROM, duration))
    s = series(run)
    if s.est_t is not None and s.f is not None:
        after = s.f[(s.est_t >= CONVERGED_FROM) & (s.est_t <= duration)]
        converged["f_rms"] = float(np.sqrt(np.mean(after * after))) if after.size else None
    e: list[float] = [] if s.e is None else [float(v) for v in s.e]
    out: dict[str, Any] = {
        "bag": str(record.bag),
        "wall_time": record.wall_time,
        "whole": whole,
        "converged": converged,
        "error_min": float(min(e)) if e else math.nan,
        "error_max": float(max(e)) if e else math.nan,
    }
    f_hat = [] if s.f_hat is None else [float(v) for v in s.f_hat if math.isfinite(v)]
    m_hat = [] if s.m_hat is None else [float(v) for v in s.m_hat if math.isfinite(v)]
    if f_hat and m_hat and s.m is not None:  # the PI baseline has no estimates
        out["f_hat_peak"] = max(abs(v) for v in f_hat)
        out["m_hat_min"], out["m_hat_max"] = min(m_hat), max(m_hat)
        out["m_true"] = float(s.m[0])
    return out, s, estimate_series(run)


def _analyse_and_plot(
    record: RunRecord, duration: float, output: Path, effort_limit: float
) -> tuple[dict[str, Any], Series, list[Path]]:
    """One run's metrics and series from its bag, and the figures of that run alone.

    The adaptive run: figures 3, 4, 5 and 7; the PI baseline: its figure 7. Figure 6 compares both
    and is drawn by the caller.
    """
    metrics, s, estimate = _analyse(record, duration)
    from fjr_control.analysis.plots import write_command, write_figures  # noqa: PLC0415 - slow

    if record.mode == "asmc":
        figures, _ = write_figures(
            s, output, label="adaptive sliding (FAT)", effort_limit=effort_limit, estimate=estimate
        )
        return metrics, s, figures
    command = write_command(
        s, output / f"fig7_command_{record.mode}.png", label="PI baseline", effort_limit=effort_limit
    )
    return metrics, s, [] if command is None else [command]


def _check_options(
    scenario_path: Path, scenario: Scenario, *, duration: float, dds: bool, dds_check: float, modes: tuple[str, ...]
) -> None:
    """InvalidArgumentError, with the option's name, for a demo that cannot run as asked."""
    if not (math.isfinite(duration) and duration > 0):
        raise InvalidArgumentError(f"--duration must be > 0, got {duration:g}")
    if not (math.isfinite(dds_check) and dds_check > 0):
        raise InvalidArgumentError(f"--dds-check must be > 0, got {dds_check:g}")
    if not modes or not set(modes) <= set(MODES):
        raise InvalidArgumentError(f"--dds-check-modes must be some of {', '.join(MODES)}, got {modes}")
    if not dds and (unmodelled := not_modelled(scenario)):
        raise InvalidArgumentError(
            f"{scenario_path}: the offline loop does not model {', '.join(unmodelled)} of fjr_controller: "
            "run the demo with --dds"
        )


def write_demo(
    *,
    scenario_path: Path | None,
    output: Path,
    duration: float | None,
    storage: str,
    domain_ids: tuple[int, ...] = (),
    force: bool = False,
    dds: bool = False,
    dds_check: float = DDS_CHECK,
    dds_check_modes: tuple[str, ...] = DDS_CHECK_MODES,
) -> int:
    """Both runs of the scenario, then their bags analysed into ``output``; 0 when done.

    ``dds`` False: the runs by the offline loop, and the first ``dds_check`` s of ``dds_check_modes``
    over DDS compared with them (a DdsCheckError if they differ); True: the whole runs over DDS.
    ``scenario_path`` None: config/paper.yaml as installed; ``duration`` None: the scenario's, else 4 s.
    """
    scenario_path = scenario_path or default_scenario()
    scenario = load_scenario(scenario_path)
    duration = duration or scenario.duration or 4.0
    _check_options(scenario_path, scenario, duration=duration, dds=dds, dds_check=dds_check, modes=dds_check_modes)
    if output.exists():
        if not force:
            raise InvalidArgumentError(f"output folder {output} exists: remove it or pass --force")
        shutil.rmtree(output)
    output.mkdir(parents=True)
    started = time.monotonic()
    joints = joint_map(scenario.sim_params)
    options = DemoOptions(
        scenario=Path(scenario_path).resolve(),
        output=output.resolve(),
        duration=duration,
        period=scenario.rig.period,
        storage=storage,
        domain_ids=domain_ids,
        joint_names=(joints.link_joint, joints.motor_joint),
    )
    checked: dict[str, int] | None = None
    if dds:
        records = run_demo(options)
    else:
        records, checked = run_offline_and_check(
            scenario, options, check_duration=min(dds_check, duration), check_modes=dds_check_modes
        )
    print("analysing the bags ...", flush=True)
    limit = scenario.controller.effort_limit
    # One after the other in this process: two worker processes, each importing rclpy, rosbags and
    # matplotlib and sending 40000-point series back, took twice the CPU (15 s against 7.5 s).
    analysed = {record.mode: _analyse_and_plot(record, duration, output, limit) for record in records}
    from fjr_control.analysis.plots import write_comparison  # noqa: PLC0415 - slow

    metrics = {mode: m for mode, (m, _, _) in analysed.items()}
    runs = {mode: s for mode, (_, s, _) in analysed.items()}
    figures = [*analysed["asmc"][2]]
    figures.append(write_comparison([("PI baseline", runs["pi"]), ("adaptive sliding (FAT)", runs["asmc"])], output))
    figures += analysed["pi"][2]
    (output / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2, allow_nan=False) + "\n")
    (output / "report.md").write_text(_report(metrics, records, duration, scenario.rig.period, checked))
    print()
    print(f"{'run':6s} {'RMS error [1, T]':>18s} {'max |e| [1, T]':>16s} {'settling':>10s} {'peak effort':>13s}")
    for mode, m in metrics.items():
        c, w = m["converged"], m["whole"]
        print(
            f"{mode:6s} {_fmt(c['rms_error'], 'rad'):>18s} {_fmt(c['max_abs_error'], 'rad'):>16s} "
            f"{_fmt(w['settling_time'], 's'):>10s} {_fmt(w['peak_effort'], 'N m'):>13s}"
        )
    for record in records:
        if "INCOMPLETE" in (text := _completeness(metrics, record)):
            print(f"warning: {record.mode}: the bag is {text}", flush=True)
    print(f"\n{len(figures)} figures, metrics.json and report.md in {output} ({time.monotonic() - started:.0f} s)")
    return 0
