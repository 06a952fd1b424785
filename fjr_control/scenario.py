"""Scenario files: ROS 2 parameter YAML with a section per node.

The same file serves ``--ros-args --params-file`` for the nodes and the
offline runner, e.g. config/paper.yaml::

    fjr_controller:
      ros__parameters: {lambda: 700.0, ...}
    fjr_plant_sim:
      ros__parameters: {period: 1.0e-4, duration: 4.0, ...}
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from fjr_control.core.config import ControllerConfig
from fjr_control.core.errors import FjrError, ScenarioError
from fjr_control.parameters import controller_config, sim_settings
from fjr_plant_sim.rig import RigConfig

CONTROLLER_NODE = "fjr_controller"
SIM_NODE = "fjr_plant_sim"


@dataclass(frozen=True)
class Scenario:
    path: Path | None
    controller_params: dict[str, Any]
    sim_params: dict[str, Any]
    controller: ControllerConfig
    rig: RigConfig
    duration: float  # s, the sim's ``duration`` (0 in the file means: the caller chooses)


def _section(document: dict[str, Any], node: str, path: Path) -> dict[str, Any]:
    for key in (node, f"/{node}", "/**"):
        block = document.get(key)
        if isinstance(block, dict) and isinstance(block.get("ros__parameters"), dict):
            return dict(block["ros__parameters"])
    raise ScenarioError(f"{path}: no '{node}: ros__parameters:' section")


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


def from_params(controller_params: dict[str, Any], sim_params: dict[str, Any], path: Path | None = None) -> Scenario:
    try:
        rig, sim = sim_settings(sim_params)
        return Scenario(path, controller_params, sim_params, controller_config(controller_params), rig, sim.duration)
    except FjrError as exc:
        where = f"{path}: " if path else ""
        raise ScenarioError(f"{where}{exc}") from exc


def load_scenario(path: str | Path) -> Scenario:
    """Read a parameter YAML; raises ScenarioError with a one-line reason."""
    path = Path(path)
    document = read_document(path)
    return from_params(_section(document, CONTROLLER_NODE, path), _section(document, SIM_NODE, path), path)
