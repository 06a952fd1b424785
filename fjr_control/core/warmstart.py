"""Warm start: the controller's learnt state to a file and back (doc/control-law.md, section 14).

What is learnt is the FAT weights w_f, w_m of (17) (f_hat(t) = w_f^T b(t),
m_hat(t) = w_m^T b(t)), the weights w_3 of the z3 estimator (core/bias.py)
and the integral of e of the integral surface. They are functions of the
reference's time over the basis period, of the residual of one nominal
model, so a file records with them what they belong to: the basis (type,
count, period), the nominal model, ``model_feedforward`` (what f_hat
learns), the surface (what the integral means) and, for the record, every
other setting of the controller (the gains). It also holds the observer
state xi and a format version.

Loading (``restore``) refuses, with one line, a file of another basis,
nominal model, feedforward or surface, or with estimates past the bounds of
core/safety.py. Different gains are accepted and named: the estimates are
the plant's, not the gains'. A warm start then differs from a cold start in
two ways only:

- the weights and the integral start at the loaded values; xi starts, as at
  every start, at the measured x2 (it observes the velocity, it is not learnt);
- the weights are held (no adaptation) while t < ``reference_ramp_time``. The
  smooth start is another trajectory than the periodic motion the weights
  were learnt on, and the Fourier basis maps its interval [0, Tr] onto the
  same phases as [T, T + Tr]: learning there would overwrite, at those
  phases, what the previous run taught.

Files are JSON (floats written with ``repr``, so a round trip is exact) and
written atomically: a temporary file in the same folder, flushed and synced,
then ``os.replace``. A crash leaves the old file or the new one, never half.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fjr_control.core.config import ControllerConfig
from fjr_control.core.controller import FlexibleJointController
from fjr_control.core.errors import EstimateBoundError, EstimatesFileError
from fjr_control.core.faults import ERROR, OK, WARN
from fjr_control.core.plant import Vector
from fjr_control.core.surface import integral_term

__all__ = ["FORMAT", "VERSION", "LearntState", "capture", "load", "restore", "save"]

FORMAT = "fjr_control learnt state"
VERSION = 1
# What the estimates are functions of: a file that differs in any of these is refused.
_IDENTITY = ("basis_type", "basis_count", "basis_period", "model_feedforward", "surface")


@dataclass(frozen=True, kw_only=True)
class LearntState:
    """The learnt state of a FlexibleJointController and the configuration it was learnt with."""

    config: dict[str, Any]  # ControllerConfig as a dict, the nominal model under "nominal"
    w_f: Vector
    w_m: Vector
    w_3: Vector | None  # None: no z3 estimator (a Legendre basis)
    xi: float | None
    integral_e: float  # rad s

    def to_json(self) -> str:
        document = {
            "format": FORMAT,
            "version": VERSION,
            "config": self.config,
            "w_f": self.w_f.tolist(),
            "w_m": self.w_m.tolist(),
            "w_3": None if self.w_3 is None else self.w_3.tolist(),
            "xi": self.xi,
            "integral_e": self.integral_e,
        }
        return json.dumps(document, indent=1, allow_nan=True)

    @classmethod
    def from_json(cls, text: str, *, source: str = "estimates") -> LearntState:
        """Parse a file's text; raises EstimatesFileError with a one-line reason."""
        try:
            document = json.loads(text)
        except json.JSONDecodeError as exc:
            raise EstimatesFileError(f"{source}: not a learnt-state file (invalid JSON: {exc.msg})") from exc
        if not isinstance(document, dict) or document.get("format") != FORMAT:
            raise EstimatesFileError(f"{source}: not a learnt-state file (no format '{FORMAT}')")
        if document.get("version") != VERSION:
            raise EstimatesFileError(
                f"{source}: format version {document.get('version')!r}, this controller reads {VERSION}"
            )
        try:
            config = document["config"]
            if not isinstance(config, dict) or not isinstance(config.get("nominal"), dict):
                raise TypeError("config is not a mapping with a nominal model")
            w_3 = document["w_3"]
            xi = document["xi"]
            state = cls(
                config=config,
                w_f=_vector(document["w_f"], "w_f"),
                w_m=_vector(document["w_m"], "w_m"),
                w_3=None if w_3 is None else _vector(w_3, "w_3"),
                xi=None if xi is None else _finite(xi, "xi"),
                integral_e=_finite(document["integral_e"], "integral_e"),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise EstimatesFileError(f"{source}: corrupt learnt-state file ({type(exc).__name__}: {exc})") from exc
        if state.w_f.shape != state.w_m.shape or (state.w_3 is not None and state.w_3.shape != state.w_f.shape):
            raise EstimatesFileError(f"{source}: corrupt learnt-state file (weight vectors of different lengths)")
        return state


def _finite(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} is not a finite number")
    return float(value)


def _vector(value: Any, name: str) -> Vector:
    if not isinstance(value, list) or not value:
        raise ValueError(f"{name} is not a non-empty list")
    return np.array([_finite(v, name) for v in value], dtype=np.float64)


def config_record(config: ControllerConfig) -> dict[str, Any]:
    """The configuration as plain JSON values (ROS-free field names, the nominal model nested)."""
    record: dict[str, Any] = json.loads(json.dumps(dataclasses.asdict(config)))  # tuples as lists, as a file has
    return record


def capture(controller: FlexibleJointController) -> LearntState:
    """The learnt state of ``controller`` now (copies)."""
    bias = controller.bias
    return LearntState(
        config=config_record(controller.config),
        w_f=controller.law.w_f.copy(),
        w_m=controller.law.w_m.copy(),
        w_3=None if bias is None else bias.w.copy(),
        xi=None if bias is None else bias.xi,
        integral_e=float(controller.law.integral_e),
    )


def restore(controller: FlexibleJointController, state: LearntState) -> list[str]:
    """Restart ``controller`` with the learnt state; return the names of the settings that differ.

    Raises EstimatesFileError, and leaves the controller as it was, for a state
    of another basis, nominal model, feedforward or surface, or past the
    estimate bounds of core/safety.py.
    """
    mine = config_record(controller.config)
    theirs = state.config
    for key in _IDENTITY:
        if theirs.get(key) != mine[key]:
            raise EstimatesFileError(f"learnt with {key} = {theirs.get(key)!r}, this controller has {mine[key]!r}")
    if theirs["nominal"] != mine["nominal"]:
        differ = sorted(k for k in mine["nominal"] if theirs["nominal"].get(k) != mine["nominal"][k])
        raise EstimatesFileError(f"learnt with another nominal model ({', '.join(differ) or 'fields'} differ)")
    if (state.w_3 is None) != (controller.bias is None):
        raise EstimatesFileError("learnt with and without the z3 estimator")
    try:
        controller.bounds.check(
            w_f=state.w_f,
            w_m=state.w_m,
            integral_term=integral_term(controller.config.lambda_, state.integral_e),
            period=controller.law.basis.period,
            w_3=state.w_3,
        )
    except EstimateBoundError as exc:
        raise EstimatesFileError(f"refused: {exc}") from exc
    controller.restart()
    controller.law.w_f = state.w_f.copy()
    controller.law.w_m = state.w_m.copy()
    controller.law.integral_e = state.integral_e
    if controller.bias is not None and state.w_3 is not None:
        controller.bias.w = state.w_3.copy()
    controller.hold_estimates_until = controller.config.reference_ramp_time
    return sorted(k for k in mine if k != "nominal" and theirs.get(k) != mine[k])


def save(path: str | os.PathLike[str], state: LearntState) -> None:
    """Write ``state`` to ``path`` atomically; raises EstimatesFileError when it cannot."""
    target = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise EstimatesFileError(f"cannot write {target}: {exc.strerror}") from exc
    try:
        with os.fdopen(fd, "w") as out:
            out.write(state.to_json())
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, target)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise EstimatesFileError(f"cannot write {target}: {exc.strerror}") from exc


def load(path: str | os.PathLike[str]) -> LearntState:
    """Read a file written by ``save``; raises EstimatesFileError with a one-line reason."""
    target = Path(path)
    try:
        text = target.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) else "not text"
        raise EstimatesFileError(f"cannot read {target}: {reason}") from exc
    return LearntState.from_json(text, source=str(target))


def warm_start(controller: FlexibleJointController, path: str) -> tuple[int, str]:
    """Load a compatible learnt state from ``path`` into the (restarted) controller, else a cold start.

    Returns (level, line for the log): OK with what happened, WARN when the file was refused.
    """
    if not os.path.exists(path):
        return OK, f"no learnt state in {path} yet: cold start"
    try:
        differ = restore(controller, load(path))
    except EstimatesFileError as exc:
        return WARN, f"learnt state refused, cold start: {exc}"
    return OK, (
        f"warm start from {path}"
        + (f" (learnt with other {', '.join(differ)})" if differ else "")
        + f"; estimates held until t = {controller.hold_estimates_until:g} s"
    )


def save_learnt(controller: FlexibleJointController, path: str) -> tuple[int, str] | None:
    """Write the learnt state if the controller stepped since its last restart (else keep the file).

    Returns None when there was nothing to write, else (level, line for the log): OK, or ERROR
    when it could not be written.
    """
    if not controller.started:
        return None
    try:
        save(path, capture(controller))
    except EstimatesFileError as exc:
        return ERROR, f"learnt state not saved: {exc}"
    return OK, f"learnt state saved to {path}"
