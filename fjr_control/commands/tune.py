r"""``fjr tune``: the gains that minimise the worst-case error over scenarios and perturbed plants.

    fjr tune SCENARIO... [--budget N] [--batch B] [--output FILE.yaml] [--report DIR]
                         [--scheduler ADDRESS [--tls-ca-file PEM --tls-cert PEM [--tls-key PEM]]]
                         [--storage URL] [--study NAME] [--seed S]
                         [--perturbations K] [--model-error F] [--uncertainty-factor K]
                         [--stamp-jitter F] [--state-loss P]
                         [--max-chatter C] [--max-clipped P]
                         [--duration S] [--window S] [--basis COUNT@PERIOD ...]
                         [--params-file FILE.yaml ...]

Optuna's ask-and-tell (a constrained multi-objective TPE sampler): each
round asks ``--batch`` trials, scores all of them in one batched run
(fjr_control/batch/: every trial x scenario x perturbation is a member; on the
Dask cluster at ``--scheduler`` if given, with its TLS files:
fjr_control/commands/scheduler.py) and tells the results. What a trial
is scored on and the constraints: fjr_control/tuning.py. The first trial is the
first scenario's own gains, so the report compares with them. ``--basis``
(repeatable) adds candidate bases to a categorical choice beside the gains;
the first scenario's own basis is always one. ``--params-file`` (repeatable)
puts a file's ``fjr_controller`` values on top of every scenario's, in order,
as ``ros2 run ... --params-file`` would (e.g. a state estimator for all). The study lives
in ``--storage`` (default: DIR/study.db with --report, else in memory): run
the same command again and it resumes, up to ``--budget`` trials in all.
The perturbed plants are the corners of a box about each scenario's nominal
model in I, K and M, of half-width ``--model-error`` (default 0.3); a digital
twin (``fjr identify --scenario``) also gives the std sigma_p of each value it
identified, and the half-width of p is then

.. math::

    w_p = e_{model} + k \, \sigma_p / |p|

with k ``--uncertainty-factor`` (default 3): the tune covers what the
identification left uncertain as well as the model error (fjr_control/tuning.py).
Every rig runs on a rig's clock and wire: ``--stamp-jitter`` (of the period, default
0.05) and ``--state-loss`` (default 0.01); 0 and 0 give the simulator's exact clock.

``--report DIR`` writes trials.csv (one row per trial in trial order),
pareto.png (worst RMS error against worst chatter, the Pareto front of the
feasible trials, the chosen point and the scenario's gains) and summary.md.
``--output FILE.yaml`` writes the chosen gains as a ROS 2 parameter file with
an ``fjr_controller`` section, for ``--params-file`` on top of the scenario's.
"""

from __future__ import annotations

import argparse
import csv
import math
import shlex
import sys
from pathlib import Path
from typing import Any

import yaml

from fjr_control.batch.engine import evaluate
from fjr_control.commands.scheduler import add_scheduler_options, cluster_from_args
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.validation import positive
from fjr_control.scenario import CONTROLLER_NODE, Scenario, from_params, load_scenario, node_params
from fjr_control.tuning import (
    BASIS,
    PERTURBED,
    SEARCH_SPACE,
    STAMP_JITTER,
    STATE_LOSS,
    UNCERTAINTY_FACTOR,
    Basis,
    basis_candidates,
    basis_of,
    gains_of,
    half_widths,
    pareto_front,
    parse_basis,
    ros_name,
    score,
    trial_members,
    trial_values,
)

STUDY = "fjr-tune"
CONSTRAINTS = ("diverged", "clipped", "chatter")


def _study(storage: str | None, name: str, seed: int) -> Any:
    # Imported here: optuna costs a second at import, and only this sub-command searches.
    import optuna  # noqa: PLC0415

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    # Constraints by Trial.set_constraint (the sampler reads them: feasible when all <= 0).
    sampler = optuna.samplers.TPESampler(
        seed=seed,
        multivariate=True,
        constant_liar=True,  # a batch's trials are asked before any is told: spread them
    )
    return optuna.create_study(
        study_name=name,
        storage=storage,
        directions=["minimize", "minimize"],
        sampler=sampler,
        load_if_exists=True,
    )


def _suggest(trial: Any, bases: list[Basis]) -> dict[str, Any]:
    """The trial's config values by field name (the basis a categorical when there are candidates)."""
    params: dict[str, Any] = {k.field: trial.suggest_float(k.field, k.low, k.high, log=k.log) for k in SEARCH_SPACE}
    if len(bases) > 1:
        params[BASIS] = trial.suggest_categorical(BASIS, [b.label for b in bases])
    return trial_values(params)


def tune(
    scenarios: list[Scenario],
    *,
    budget: int,
    batch: int,
    storage: str | None,
    study_name: str = STUDY,
    seed: int = 0,
    perturbations: int = 4,
    model_error: float = 0.3,
    uncertainty_factor: float = UNCERTAINTY_FACTOR,
    angle_noise: float = 0.25,
    stamp_jitter: float = STAMP_JITTER,
    state_loss: float = STATE_LOSS,
    max_chatter: float = math.inf,
    max_clipped: float = 0.1,
    duration: float = 8.0,
    window: float = 2.0,
    scheduler: str | None = None,
    security: Any = None,
    bases: tuple[Basis, ...] = (),
    log: Any = None,
) -> Any:
    """Run the study up to ``budget`` finished trials; return it.

    ``bases``: candidate bases beside the first scenario's own (none: the basis is each file's).
    """
    study = _study(storage, study_name, seed)
    done = [t for t in study.trials if t.state.is_finished()]
    candidates = basis_candidates(basis_of(scenarios[0].controller), bases) if bases else []
    if not study.trials:
        # The scenario's own gains are the first trial: the hand-tuned point to beat.
        own = gains_of(scenarios[0].controller)
        first: dict[str, Any] = {k.field: min(max(own[k.field], k.low), k.high) for k in SEARCH_SPACE}
        if len(candidates) > 1:
            first[BASIS] = candidates[0].label
        study.enqueue_trial(first)
    while len(done) < budget:
        trials = [study.ask() for _ in range(min(batch, budget - len(done)))]
        gains = [_suggest(trial, candidates) for trial in trials]
        members = [
            m
            for g in gains
            for m in trial_members(
                g,
                scenarios,
                perturbations=perturbations,
                model_error=model_error,
                angle_noise=angle_noise,
                stamp_jitter=stamp_jitter,
                state_loss=state_loss,
                uncertainty_factor=uncertainty_factor,
            )
        ]
        results = evaluate(members, duration=duration, window=window, scheduler=scheduler, security=security)
        per_trial = len(members) // len(trials)
        for i, trial in enumerate(trials):
            s = score(results[i * per_trial : (i + 1) * per_trial], scenarios=len(scenarios))
            constraints = s.constraints(max_chatter=max_chatter, max_clipped=max_clipped)
            for name, value in zip(CONSTRAINTS, constraints, strict=True):
                trial.set_constraint(name, value)
            trial.set_user_attr("constraints", constraints)
            trial.set_user_attr("worst_clipped", s.worst_clipped)
            trial.set_user_attr("diverged", s.diverged)
            trial.set_user_attr("per_scenario_rms", [v if math.isfinite(v) else 1e300 for v in s.per_scenario_rms])
            # Optuna takes finite values: a diverged trial is infeasible anyway (its constraint says so).
            study.tell(trial, [_finite(s.worst_rms), _finite(s.worst_chatter)])
        done = [t for t in study.trials if t.state.is_finished()]
        if log is not None:
            best = chosen(study)
            best_text = f"best feasible worst RMS {best.values[0]:.3g} rad" if best is not None else "none feasible yet"
            print(f"{len(done)}/{budget} trials ({len(members)} runs this round): {best_text}", file=log)
    return study


def _finite(value: float) -> float:
    return value if math.isfinite(value) else 1e300


def _feasible(trial: Any) -> bool:
    return all(c <= 0.0 for c in trial.user_attrs.get("constraints", [1.0]))


def chosen(study: Any) -> Any:
    """The feasible trial of least worst RMS (then least chatter); None if none is feasible."""
    feasible = [t for t in study.trials if t.values is not None and _feasible(t)]
    return min(feasible, key=lambda t: (t.values[0], t.values[1], t.number)) if feasible else None


def write_params(path: Path, trial: Any, *, command: str) -> None:
    """The chosen gains as a ROS 2 parameter file (fjr_controller section), the command in its header."""
    params = {ros_name(name): value for name, value in trial_values(trial.params).items()}
    header = (
        f"# Gains chosen by fjr tune (trial {trial.number}): worst RMS error {trial.values[0]:.4g} rad,\n"
        f"# worst command chatter {trial.values[1]:.4g} N m/s over its scenarios and perturbed plants.\n"
        f"#   {command}\n"
        "# Use on top of a scenario: --ros-args --params-file SCENARIO.yaml --params-file THIS.yaml\n"
    )
    path.write_text(header + yaml.safe_dump({"fjr_controller": {"ros__parameters": params}}, sort_keys=False))


def write_report(directory: Path, study: Any, *, scenarios: list[Scenario], command: str) -> None:
    """trials.csv, pareto.png and summary.md in ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    trials = sorted((t for t in study.trials if t.values is not None), key=lambda t: t.number)
    names = [k.field for k in SEARCH_SPACE]
    own_basis = basis_of(scenarios[0].controller)
    with open(directory / "trials.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ["trial", *names, "basis_count", "basis_period"]
            + ["worst_rms_error", "worst_chatter", "worst_clipped", "diverged", "feasible"]
        )
        for t in trials:
            basis = parse_basis(t.params[BASIS]) if BASIS in t.params else own_basis
            writer.writerow(
                [t.number, *(t.params[n] for n in names), basis.count, basis.period, *t.values]
                + [t.user_attrs["worst_clipped"], t.user_attrs["diverged"], _feasible(t)]
            )
    feasible = [t for t in trials if _feasible(t)]
    front = [feasible[i] for i in pareto_front([(t.values[0], t.values[1]) for t in feasible])]
    best = chosen(study)
    _plot(directory / "pareto.png", trials, front, best, trials[0] if trials else None)
    lines = [f"# fjr tune\n\n    {command}\n", f"{len(trials)} trials, {len(feasible)} feasible.\n"]
    if best is not None:
        lines.append(
            f"Chosen: trial {best.number}, worst RMS {best.values[0]:.4g} rad, chatter {best.values[1]:.4g} N m/s\n"
        )
        lines.append("| gain | chosen | " + (scenarios[0].path.name if scenarios[0].path else "scenario") + " |")
        lines.append("|---|---|---|")
        own = gains_of(scenarios[0].controller)
        lines.extend(f"| {ros_name(n)} | {best.params[n]:.4g} | {own[n]:.4g} |" for n in names)
        chosen_basis = parse_basis(best.params[BASIS]) if BASIS in best.params else own_basis
        lines.append(f"| basis (count@period s) | {chosen_basis.label} | {own_basis.label} |")
        lines.append("\nWorst RMS error per scenario (rad): chosen vs trial 0 (the scenario's own gains)\n")
        lines.append("| scenario | chosen | own gains |")
        lines.append("|---|---|---|")
        first = trials[0]
        for i, sc in enumerate(scenarios):
            label = sc.path.name if sc.path else f"scenario {i}"
            ours, theirs = best.user_attrs["per_scenario_rms"][i], first.user_attrs["per_scenario_rms"][i]
            lines.append(f"| {label} | {ours:.4g} | {theirs:.4g} |")
    lines.append("\nPareto front (feasible): trial, worst RMS [rad], worst chatter [N m/s]\n")
    lines.extend(f"- {t.number}: {t.values[0]:.4g}, {t.values[1]:.4g}" for t in front)
    (directory / "summary.md").write_text("\n".join(lines) + "\n")


def _plot(path: Path, trials: list[Any], front: list[Any], best: Any, own: Any) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
    shown = [t for t in trials if t.values[0] < 1e299 and t.values[1] < 1e299]
    ok = [t for t in shown if _feasible(t)]
    bad = [t for t in shown if not _feasible(t)]
    ax.scatter([t.values[1] for t in bad], [t.values[0] for t in bad], s=10, c="0.75", label="infeasible")
    ax.scatter([t.values[1] for t in ok], [t.values[0] for t in ok], s=12, c="tab:blue", label="feasible")
    if front:
        ax.plot([t.values[1] for t in front], [t.values[0] for t in front], "-o", c="tab:orange", ms=4, label="Pareto")
    if own is not None and own.values[0] < 1e299:
        ax.scatter([own.values[1]], [own.values[0]], marker="s", s=60, c="k", label="scenario's gains")
    if best is not None:
        ax.scatter([best.values[1]], [best.values[0]], marker="*", s=160, c="tab:red", label="chosen")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("worst command chatter: total variation of u [N m/s]")
    ax.set_ylabel("worst RMS tracking error [rad]")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def overlay(scenario: Scenario, path: Path) -> Scenario:
    """``scenario`` with the ``fjr_controller`` values of the parameter file at ``path`` on top.

    The file is read by the scenario reader's rules (``fjr_controller``, ``/fjr_controller`` or ``/**``).
    The scenario's identified stds stay (they are the twin's, whatever nominal model goes on top).
    """
    values = node_params(path, CONTROLLER_NODE)
    controller = {**scenario.controller_params, **values}
    return from_params(controller, scenario.sim_params, scenario.path, model_std=scenario.model_std)


def _tune(args: argparse.Namespace) -> int:
    positive("duration", args.duration)
    if not 0.0 < args.window <= args.duration:
        raise InvalidArgumentError(f"window must be in (0, duration], got {args.window}")
    if args.budget < 1 or args.batch < 1:
        raise InvalidArgumentError("--budget and --batch must be >= 1")
    scheduler, security = cluster_from_args(args)
    scenarios = [load_scenario(p) for p in args.scenario]
    for extra in args.params_file:
        scenarios = [overlay(sc, extra) for sc in scenarios]
    for sc in scenarios:
        if sc.model_std and args.perturbations > 0:
            # Said before the study starts (and a width of 1 or more refused then): what the stds did.
            widths = half_widths(sc, model_error=args.model_error, uncertainty_factor=args.uncertainty_factor)
            text = ", ".join(f"{name} +-{100 * w:.3g} %" for name, w in zip(PERTURBED, widths, strict=True))
            print(f"{sc.path}: perturbed by {text} (model error and {args.uncertainty_factor:g} identified stds)")
    storage = args.storage
    if storage is None and args.report is not None:
        args.report.mkdir(parents=True, exist_ok=True)
        storage = f"sqlite:///{args.report / 'study.db'}"
    command = "fjr tune " + " ".join(shlex.quote(a) for a in args.argv)
    study = tune(
        scenarios,
        budget=args.budget,
        batch=args.batch,
        storage=storage,
        study_name=args.study,
        seed=args.seed,
        perturbations=args.perturbations,
        model_error=args.model_error,
        uncertainty_factor=args.uncertainty_factor,
        angle_noise=args.angle_noise,
        stamp_jitter=args.stamp_jitter,
        state_loss=args.state_loss,
        max_chatter=args.max_chatter,
        max_clipped=args.max_clipped,
        duration=args.duration,
        window=args.window,
        scheduler=scheduler,
        security=security,
        bases=tuple(parse_basis(b) for b in args.basis),
        log=sys.stdout,
    )
    best = chosen(study)
    if args.report is not None:
        write_report(args.report, study, scenarios=scenarios, command=command)
        print(f"wrote {args.report}/trials.csv, pareto.png, summary.md")
    if best is None:
        print("no trial met the constraints: nothing chosen", file=sys.stderr)
        return 1
    gains = ", ".join(f"{ros_name(name)} {value:.4g}" for name, value in trial_values(best.params).items())
    print(
        f"chosen trial {best.number}: worst RMS {best.values[0]:.3g} rad, chatter {best.values[1]:.3g} N m/s: {gains}"
    )
    if args.output is not None:
        write_params(args.output, best, command=command)
        print(f"wrote {args.output}")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    sub = subparsers.add_parser("tune", help="gains by Optuna over scenarios x perturbed plants, batched")
    sub.add_argument("scenario", type=Path, nargs="+", help="parameter YAML files (fjr_controller, fjr_plant_sim)")
    sub.add_argument("--budget", type=int, default=128, help="trials in the study in all (default 128)")
    sub.add_argument("--batch", type=int, default=32, help="trials asked and scored together (default 32)")
    sub.add_argument("--output", type=Path, help="write the chosen gains as a ROS 2 parameter file")
    sub.add_argument("--report", type=Path, help="directory for trials.csv, pareto.png, summary.md (and study.db)")
    add_scheduler_options(sub)
    sub.add_argument("--storage", help="Optuna storage URL (default: DIR/study.db with --report, else memory)")
    sub.add_argument("--study", default=STUDY, help=f"study name in the storage (default {STUDY})")
    sub.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    sub.add_argument("--perturbations", type=int, default=4, help="perturbed rigs per scenario (default 4)")
    sub.add_argument("--model-error", type=float, default=0.3, help="+- fraction of I, K, M (default 0.3)")
    sub.add_argument(
        "--uncertainty-factor",
        type=float,
        default=UNCERTAINTY_FACTOR,
        help=f"k: a twin's identified std times k widens each +- (default {UNCERTAINTY_FACTOR:g})",
    )
    sub.add_argument("--max-chatter", type=float, default=math.inf, help="bound on the chatter, N m/s (default none)")
    sub.add_argument(
        "--angle-noise", type=float, default=0.25, help="encoder noise of the perturbed rigs, counts std (default 0.25)"
    )
    sub.add_argument(
        "--stamp-jitter",
        type=float,
        default=STAMP_JITTER,
        help=f"std of the rigs' sampling intervals, a fraction of the period (default {STAMP_JITTER:g})",
    )
    sub.add_argument(
        "--state-loss",
        type=float,
        default=STATE_LOSS,
        help=f"probability that a rig's state is lost (default {STATE_LOSS:g})",
    )
    sub.add_argument(
        "--max-clipped", type=float, default=0.1, help="largest share of clipped steps in the window (default 0.1)"
    )
    sub.add_argument("--duration", type=float, default=8.0, help="simulated seconds per run (default 8)")
    sub.add_argument("--window", type=float, default=2.0, help="figures over the last WINDOW s (default 2)")
    sub.add_argument(
        "--basis",
        action="append",
        default=[],
        metavar="COUNT@PERIOD",
        help="a candidate basis, PERIOD in s or 2pi/W (repeatable; the first scenario's own is always one)",
    )
    sub.add_argument(
        "--params-file",
        action="append",
        default=[],
        type=Path,
        metavar="FILE.yaml",
        help="fjr_controller values on top of every scenario's (repeatable, in order)",
    )
    sub.set_defaults(handler=_tune)
