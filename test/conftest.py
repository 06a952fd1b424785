"""Shared fixtures and markers.

The tree mirrors what a test needs: ``unit/`` runs no DDS, ``ros/`` starts nodes over DDS (marked
``ros``), ``system/`` builds, installs or runs the whole demo (marked ``ros`` and ``slow``).
``pytest -m "not ros and not slow"`` is the fast loop. ROS tests take ``launcher`` (node processes
in a private domain), ``ros_context`` (an in-test rclpy context), ``probe`` (an in-test node) and
``rig`` (the probe as the rig of one controller). The harness package (``test/harness``) is on
the path through pytest.ini's ``pythonpath``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from harness.faults import Rig
from harness.launch import Launcher, private_domain
from harness.probe import Probe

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


@pytest.fixture
def probe(ros_context: Any) -> Iterator[Probe]:
    """An in-test node on the test's private domain."""
    p = Probe(ros_context)
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def rig(probe: Probe) -> Rig:
    """The probe as the rig of one controller: publishes states, waits for their commands."""
    return Rig(probe)


TEST_ROOT = Path(__file__).parent
# Unit tests that take more than a few seconds each (offline runs of whole scenarios).
SLOW_UNIT = frozenset(
    {
        "test_estimator.py",
        "test_identify.py",
        "test_real_rig.py",
        "test_sweep.py",
    }
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark by place: ros/ is ``ros``; system/ is ``ros`` and ``slow``; the slow unit files ``slow``."""
    for item in items:
        part = Path(str(item.path)).relative_to(TEST_ROOT).parts
        if part[0] in ("ros", "system"):
            item.add_marker(pytest.mark.ros)
        if part[0] == "system" or (part[0] == "unit" and part[-1] in SLOW_UNIT):
            item.add_marker(pytest.mark.slow)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    report = yield
    setattr(item, f"rep_{report.when}", report)
    return report


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """The fault tests' tally: bad inputs fed per kind, commands checked, unsafe commands seen."""
    faultkit = sys.modules.get("harness.faults")
    if faultkit is None or not (faultkit.FED or faultkit.CHECKED):
        return
    write = terminalreporter.write_line
    write(f"faults fed: {sum(faultkit.FED.values())} bad inputs of {len(faultkit.FED)} kinds")
    for kind, count in sorted(faultkit.FED.items()):
        write(f"  {count:6d}  {kind}")
    write(f"commands checked: {dict(faultkit.CHECKED)}; unsafe: {sum(faultkit.UNSAFE.values())}")
    for name, values in faultkit.MEASURED.items():
        write(f"{name}: " + ", ".join(f"{v:.4f}" for v in values))
