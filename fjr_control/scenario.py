"""Scenario files: ROS 2 parameter YAML with a section per node.

The same file serves ``--ros-args --params-file`` for the nodes and the
offline runner, e.g. config/paper.yaml::

    fjr_controller:
      ros__parameters: {lambda: 700.0, ...}
    fjr_plant_sim:
      ros__parameters: {period: 1.0e-4, duration: 4.0, ...}

A digital twin written by ``fjr identify --scenario`` has a third section,
``fjr_identify``, with the standard deviation of each identified value
(``stiffness_std: 0.0061``, in the parameter's own unit; ``MODEL_STD_NAMES``).
No node has that name, so ``ros2 run ... --params-file`` skips it; ``fjr tune``
widens its perturbed plants by it (fjr_control/tuning.py). The section is
optional: a file without it has no stds (``Scenario.model_std`` is empty).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from fjr_control.core.config import ControllerConfig
from fjr_control.core.errors import FjrError, ScenarioError
from fjr_control.parameters import controller_config, sim_settings
from fjr_plant_sim.rig import RigConfig

CONTROLLER_NODE = "fjr_controller"
SIM_NODE = "fjr_plant_sim"
MODEL_STD_NODE = "fjr_identify"  # the twin's identified stds: a section no node reads
# The identified values a twin gives a std for (the nominal model's and the sim's names).
MODEL_STD_NAMES = (
    "link_inertia",
    "stiffness",
    "rotor_inertia",
    "mass",
    "link_friction",
    "motor_friction",
    "link_coulomb",
    "motor_coulomb",
)
STD_SUFFIX = "_std"


@dataclass(frozen=True)
class Scenario:
    path: Path | None
    controller_params: dict[str, Any]
    sim_params: dict[str, Any]
    controller: ControllerConfig
    rig: RigConfig
    duration: float  # s, the sim's ``duration`` (0 in the file means: the caller chooses)
    # The identification's std of each value by parameter name, in its unit (empty: none known).
    model_std: dict[str, float] = field(default_factory=dict)


def _find_section(document: dict[str, Any], node: str, *, wildcard: bool = True) -> dict[str, Any] | None:
    for key in (node, f"/{node}", "/**") if wildcard else (node, f"/{node}"):
        block = document.get(key)
        if isinstance(block, dict) and isinstance(block.get("ros__parameters"), dict):
            return dict(block["ros__parameters"])
    return None


def _section(document: dict[str, Any], node: str, path: Path) -> dict[str, Any]:
    block = _find_section(document, node)
    if block is None:
        raise ScenarioError(f"{path}: no '{node}: ros__parameters:' section")
    return block


def model_std_of(values: dict[str, Any], path: Path | None = None) -> dict[str, float]:
    """The ``fjr_identify`` section's ``NAME_std`` values as {NAME: std}; raises ScenarioError on a bad one."""
    where = f"{path}: " if path else ""
    out: dict[str, float] = {}
    for key, value in values.items():
        name = key.removesuffix(STD_SUFFIX)
        if not key.endswith(STD_SUFFIX) or name not in MODEL_STD_NAMES:
            known = ", ".join(n + STD_SUFFIX for n in MODEL_STD_NAMES)
            raise ScenarioError(f"{where}{MODEL_STD_NODE}: unknown key {key!r} (known: {known})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
            raise ScenarioError(f"{where}{MODEL_STD_NODE}: {key} must be a finite number >= 0, got {value!r}")
        out[name] = float(value)
    return out


def read_document(path: Path) -> dict[str, Any]:
    """The mapping of node names of a parameter YAML; raises ScenarioError with a one-line reason."""
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path} is not valid YAML: {str(exc).splitlines()[0]}") from exc
    if not isinstance(document, dict):
        raise ScenarioError(f"{path}: expected a mapping of node names")
    return document


def node_params(path: str | Path, node: str = CONTROLLER_NODE) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in a parameter YAML (``node``, ``/node`` or ``/**``, in that order)."""
    path = Path(path)
    return _section(read_document(path), node, path)


def from_params(
    controller_params: dict[str, Any],
    sim_params: dict[str, Any],
    path: Path | None = None,
    *,
    model_std: dict[str, float] | None = None,
) -> Scenario:
    """The scenario of two sections' values; ``model_std``: the identified stds (``model_std_of``), if any."""
    try:
        rig, sim = sim_settings(sim_params)
        config = controller_config(controller_params)
        return Scenario(path, controller_params, sim_params, config, rig, sim.duration, dict(model_std or {}))
    except FjrError as exc:
        where = f"{path}: " if path else ""
        raise ScenarioError(f"{where}{exc}") from exc


def load_scenario(path: str | Path) -> Scenario:
    """Read a parameter YAML; raises ScenarioError with a one-line reason."""
    path = Path(path)
    document = read_document(path)
    stds = _find_section(document, MODEL_STD_NODE, wildcard=False)  # a /** block is the nodes', not the stds
    return from_params(
        _section(document, CONTROLLER_NODE, path),
        _section(document, SIM_NODE, path),
        path,
        model_std=model_std_of(stds, path) if stds is not None else None,
    )
