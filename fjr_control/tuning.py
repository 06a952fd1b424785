r"""Gains chosen by simulation: the search space, the perturbed plants, the scores of ``fjr tune``.

A trial is one set of gains (``SEARCH_SPACE``, on top of each scenario's
own controller). It is scored on every scenario and, per scenario, on the
file's own rig plus ``perturbations`` rigs whose true plant is the nominal
model scaled by 1 +- w_p in p = I, K and M (the corners of that box, in
a fixed order; ``half_widths``), each with ``angle_noise`` encoder counts (std) of angle noise
(its own seed) on the file's quantisation, delay and loads; one more with a period more of
delay. Every rig gets a rig's clock and wire: ``stamp_jitter`` (a fraction of the period,
default 5 %) and ``state_loss`` (default 1 %), each only where the file has less; one batch
shares its clock and wire (fjr_control/batch/rig.py ``timing_key``), so with either on every
rig of a scenario has the one seed ``TIMING_SEED`` (the same clock, wire and noise draws: common
random numbers across the perturbed plants). The objectives, both minimised, are the worst RMS tracking error over
all of them and the worst command chatter (total variation of u per second,
N m/s); the constraints (each feasible when <= 0) are no divergence, no
more than a share of clipped commands over the window (the effort stays
inside the limit; a quantised differenced velocity clips ~4 % of the steps of
today's rig gains) and the chatter bound.

The box's half-width per parameter is the default model error widened by what
the identification left uncertain, when the scenario says (a digital twin's
``fjr_identify`` section, fjr_control/scenario.py):

.. math::

    w_p = e_{model} + k \, \sigma_p / |p|,

with ``model_error`` e_model, ``uncertainty_factor`` k (default 3: an unbiased
estimate is rarely more than 3 std off the truth) and sigma_p the std of p.
A scenario without stds (every shipped file) has w_p = e_model, as before.

The basis count and period may be searched too, as a categorical over a few
candidates (``Basis``, ``COUNT@PERIOD``): they fix the shape of a batch, so a
round's members with different ones run as separate batches (``group_key``
of fjr_control/batch/loop.py); the first scenario's own basis is always a
candidate (the first), so trial 0 is the file's controller.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from fjr_control.batch.loop import Member, MemberResult
from fjr_control.core.config import ControllerConfig
from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.spec import field_specs
from fjr_control.scenario import Scenario


@dataclass(frozen=True)
class Knob:
    """One tuned gain: its config field, range and scale."""

    field: str
    low: float
    high: float
    log: bool


SEARCH_SPACE = (
    Knob("lambda_", 40.0, 200.0, log=False),
    Knob("eta", 10.0, 400.0, log=True),
    Knob("gamma_f", 100.0, 10000.0, log=True),
    Knob("accel_bias_gain", 10.0, 1000.0, log=True),
    Knob("accel_bias_observer_gain", 20.0, 300.0, log=True),
    Knob("adaptation_leakage", 0.01, 1.0, log=True),
)
ROS_NAMES = dict(field_specs(ControllerConfig))
BASIS = "basis"  # the name of the categorical basis parameter in a trial


@dataclass(frozen=True)
class Basis:
    """A candidate basis: ``count`` functions over ``period`` s (each candidate is its own batch)."""

    count: int
    period: float  # s

    @property
    def label(self) -> str:
        """``COUNT@PERIOD`` (the period's repr: it parses back to the same float), as Optuna stores the choice."""
        return f"{self.count}@{self.period!r}"


def parse_basis(text: str) -> Basis:
    """``COUNT@PERIOD``, the period in s or as ``2pi/W`` with W in rad/s (``117@2pi/1.3``)."""
    count_text, sep, period_text = text.partition("@")
    try:
        count = int(count_text)
        if period_text.startswith("2pi/"):
            period = 2.0 * math.pi / float(period_text[4:])
        else:
            period = float(period_text)
    except (ValueError, ZeroDivisionError) as exc:
        raise InvalidArgumentError(f"a basis is COUNT@PERIOD (e.g. 31@1.2566 or 117@2pi/1.3), got {text!r}") from exc
    if not sep or count < 1 or not (math.isfinite(period) and period > 0.0):
        raise InvalidArgumentError(f"a basis is COUNT@PERIOD with COUNT >= 1 and PERIOD > 0 s, got {text!r}")
    return Basis(count, period)


def basis_of(config: ControllerConfig) -> Basis:
    return Basis(config.basis_count, config.basis_period)


def basis_candidates(own: Basis, extra: Sequence[Basis]) -> list[Basis]:
    """The scenario's own basis first, then the others (by label, without repeats)."""
    out = [own]
    for b in extra:
        if b.label not in {c.label for c in out}:
            out.append(b)
    return out


def trial_values(params: dict[str, Any]) -> dict[str, Any]:
    """A trial's config values by field name: the gains, and basis_count / basis_period if the basis was searched."""
    values: dict[str, Any] = {k.field: float(params[k.field]) for k in SEARCH_SPACE}
    if BASIS in params:
        basis = parse_basis(str(params[BASIS]))
        values["basis_count"], values["basis_period"] = basis.count, basis.period
    return values


def ros_name(field: str) -> str:
    return ROS_NAMES[field].name


def gains_of(config: ControllerConfig) -> dict[str, float]:
    """The searched gains of a configuration (a scenario's own, to compare with)."""
    return {k.field: float(getattr(config, k.field)) for k in SEARCH_SPACE}


STAMP_JITTER = 0.05  # of the period: fjr tune's default clock
UNCERTAINTY_FACTOR = 3.0  # k: identified stds added to the model error in each half-width
PERTURBED = ("link_inertia", "stiffness", "mass")  # the box's axes, in the corners' order
STATE_LOSS = 0.01  # fjr tune's default wire
TIMING_SEED = 1000  # every rig of a scenario, when its clock or wire has faults


def perturbed_rigs(
    scenario: Scenario,
    *,
    perturbations: int,
    model_error: float,
    angle_noise: float,
    stamp_jitter: float = 0.0,
    state_loss: float = 0.0,
    uncertainty_factor: float = UNCERTAINTY_FACTOR,
) -> list[Any]:
    """The file's rig, then ``perturbations`` rigs around the nominal model (module docstring).

    ``stamp_jitter`` (a fraction of the period) and ``state_loss`` (a probability) on every rig,
    where the file has less. ``uncertainty_factor``: k of ``half_widths`` (used only where the
    scenario has identified stds).
    """
    if not 0.0 <= model_error < 1.0:
        raise InvalidArgumentError(f"model_error must be in [0, 1), got {model_error}")
    if not 0.0 <= stamp_jitter <= 1.0 or not 0.0 <= state_loss < 0.99:
        raise InvalidArgumentError(
            f"stamp_jitter must be in [0, 1] periods and state_loss in [0, 0.99), got {stamp_jitter}, {state_loss}"
        )
    widths = half_widths(scenario, model_error=model_error, uncertainty_factor=uncertainty_factor)
    rigs = _perturbed(scenario, perturbations=perturbations, widths=widths, angle_noise=angle_noise)
    jitter = max(scenario.rig.stamp_jitter, stamp_jitter * scenario.rig.period)
    loss = max(scenario.rig.state_loss, state_loss)
    if jitter > 0.0 or loss > 0.0:
        rigs = [replace(r, stamp_jitter=jitter, state_loss=loss, seed=TIMING_SEED) for r in rigs]
    return rigs


def half_widths(scenario: Scenario, *, model_error: float, uncertainty_factor: float) -> tuple[float, ...]:
    r"""The box's half-width of each of ``PERTURBED`` (I, K, M), fractions of the nominal value.

    .. math::

        w_p = e_{model} + k \, \sigma_p / |p|

    sigma_p from the scenario's identified stds (0 where it has none, or where p is 0: a scale
    of 0 is 0 whatever the width). Raises InvalidArgumentError when a width reaches 1 (the
    corner's plant would have a value <= 0).
    """
    if not (math.isfinite(uncertainty_factor) and uncertainty_factor >= 0.0):
        raise InvalidArgumentError(f"uncertainty_factor must be finite and >= 0, got {uncertainty_factor}")
    nominal = scenario.controller.nominal
    widths = []
    for name in PERTURBED:
        value = abs(float(getattr(nominal, name)))
        std = scenario.model_std.get(name, 0.0)
        relative = std / value if value > 0.0 else 0.0
        width = model_error + uncertainty_factor * relative
        if width >= 1.0:
            raise InvalidArgumentError(
                f"the perturbation of {name} is model_error {model_error:g} + {uncertainty_factor:g} x its identified"
                f" std ({relative:.3g} of its value) = {width:.3g}: it must stay below 1"
            )
        widths.append(width)
    return tuple(widths)


def _perturbed(scenario: Scenario, *, perturbations: int, widths: Sequence[float], angle_noise: float) -> list[Any]:
    rigs = [scenario.rig]
    nominal = scenario.controller.nominal
    corners = list(itertools.product(*((1.0 + w, 1.0 - w) for w in widths)))
    for j in range(perturbations):
        if j == perturbations - 1 and perturbations > 1:
            # The last one: the file's own plant, one period more of delay.
            rigs.append(replace(scenario.rig, delay_periods=scenario.rig.delay_periods + 1, seed=1000 + j))
            continue
        inertia, stiffness, mass = corners[j % len(corners)]
        plant = nominal.scaled(link_inertia=inertia, stiffness=stiffness, mass=mass)
        noise = angle_noise if scenario.rig.encoder_counts > 0 else 0.0
        rigs.append(replace(scenario.rig, plant=plant, angle_noise_counts=noise, seed=1000 + j))
    return rigs


def trial_members(
    gains: dict[str, Any],
    scenarios: Sequence[Scenario],
    *,
    perturbations: int,
    model_error: float,
    angle_noise: float = 0.25,
    stamp_jitter: float = 0.0,
    state_loss: float = 0.0,
    uncertainty_factor: float = UNCERTAINTY_FACTOR,
) -> list[Member]:
    """The members one trial is scored on, scenario by scenario, in the order of ``perturbed_rigs``.

    ``gains``: config values by field or ROS name (``trial_values``: the gains, maybe the basis).
    ``stamp_jitter`` (of the period), ``state_loss``: the rigs' clock and wire (``fjr tune`` passes
    ``STAMP_JITTER`` and ``STATE_LOSS`` by default); ``uncertainty_factor``: k of ``half_widths``.
    """
    out = []
    for scenario in scenarios:
        controller = scenario.controller.with_values(**gains)
        for rig in perturbed_rigs(
            scenario,
            perturbations=perturbations,
            model_error=model_error,
            angle_noise=angle_noise,
            stamp_jitter=stamp_jitter,
            state_loss=state_loss,
            uncertainty_factor=uncertainty_factor,
        ):
            out.append(Member(controller, rig))
    return out


@dataclass(frozen=True)
class Score:
    """A trial's figures over its members: the objectives and the constraints."""

    worst_rms: float  # rad
    worst_chatter: float  # N m/s
    worst_clipped: float  # share of the window's steps
    diverged: int  # members that diverged
    per_scenario_rms: tuple[float, ...]  # the worst RMS of each scenario's members

    def constraints(self, *, max_chatter: float, max_clipped: float) -> list[float]:
        """Optuna's constraints, each feasible when <= 0."""
        chatter = self.worst_chatter - max_chatter if math.isfinite(max_chatter) else -1.0
        return [float(self.diverged), self.worst_clipped - max_clipped, chatter]

    def feasible(self, *, max_chatter: float, max_clipped: float) -> bool:
        return all(c <= 0.0 for c in self.constraints(max_chatter=max_chatter, max_clipped=max_clipped))


def score(results: Sequence[MemberResult], *, scenarios: int) -> Score:
    """The worst case over a trial's members (``scenarios`` equal blocks, as ``trial_members`` orders them)."""
    if not results or len(results) % scenarios:
        raise InvalidArgumentError("a trial has the same number of members per scenario")
    per = len(results) // scenarios

    def worst(values: list[float]) -> float:
        return math.inf if any(not math.isfinite(v) for v in values) else max(values)

    rms = [r.rms_error if not r.diverged else math.inf for r in results]
    return Score(
        worst_rms=worst(rms),
        worst_chatter=worst([r.u_total_variation_rate for r in results]),
        worst_clipped=max(r.clipped_share if math.isfinite(r.clipped_share) else 1.0 for r in results),
        diverged=sum(r.diverged for r in results),
        per_scenario_rms=tuple(worst(rms[i * per : (i + 1) * per]) for i in range(scenarios)),
    )


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point dominates (both coordinates minimised), by the first coordinate."""
    front = []
    for i, (a, b) in enumerate(points):
        dominated = any((c <= a and d <= b and (c < a or d < b)) for j, (c, d) in enumerate(points) if j != i)
        if not dominated and math.isfinite(a) and math.isfinite(b):
            front.append(i)
    return sorted(front, key=lambda i: points[i])
