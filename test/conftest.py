"""Shared fixtures. ROS tests take ``launcher`` (processes) and ``ros_context`` (an in-test rclpy node)."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from rosutil import Launcher, private_domain

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def ros_domain() -> Iterator[int]:
    with private_domain() as domain:
        yield domain


@pytest.fixture
def launcher(ros_domain: int, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Launcher]:
    launch = Launcher(ros_domain, tmp_path)
    try:
        yield launch
    finally:
        launch.stop_all()
        report = getattr(request.node, "rep_call", None)
        if report is not None and report.failed:
            print(launch.logs())


@pytest.fixture
def ros_context(ros_domain: int) -> Iterator[Any]:
    """An rclpy context on the test's private domain (init here, shut down after)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    report = yield
    setattr(item, f"rep_{report.when}", report)
    return report


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """The fault tests' tally: bad inputs fed per kind, commands checked, unsafe commands seen."""
    faultkit = sys.modules.get("faultkit")
    if faultkit is None or not (faultkit.FED or faultkit.CHECKED):
        return
    write = terminalreporter.write_line
    write(f"faults fed: {sum(faultkit.FED.values())} bad inputs of {len(faultkit.FED)} kinds")
    for kind, count in sorted(faultkit.FED.items()):
        write(f"  {count:6d}  {kind}")
    write(f"commands checked: {dict(faultkit.CHECKED)}; unsafe: {sum(faultkit.UNSAFE.values())}")
    for name, values in faultkit.MEASURED.items():
        write(f"{name}: " + ", ".join(f"{v:.4f}" for v in values))
