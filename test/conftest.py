"""Shared fixtures and markers.

The tree mirrors what a test needs: ``unit/`` runs no DDS, ``ros/`` starts nodes over DDS,
``system/`` builds, installs or runs the whole demo. ROS tests take ``launcher`` (node processes
in a private domain), ``ros_context`` (an in-test rclpy context), ``probe`` (an in-test node) and
``rig`` (the probe as the rig of one controller); all of them rest on ``ros_domain``. The harness
package (``test/harness``) is on the path through pytest.ini's ``pythonpath``.

Markers are set per test, by what the test does, not by its file:

- ``ros``: added here to every test that uses ``ros_domain`` (so any of the fixtures above). A
  new DDS test that takes one of them is marked without anything written.
- ``slow``: written on the test (``@pytest.mark.slow``, or ``pytestmark`` for a file of them) when
  its call takes more than about 3 s on an idle 2-core machine: whole offline scenario runs,
  fits, builds. The session summary lists every test neither ``ros`` nor ``slow`` whose call took
  longer than ``SLOW_SECONDS``, so a new one is seen (a hint, as a loaded machine lengthens all).
- ``timing``: written on a test that asserts a wall-clock bound (a timeout's length); such a
  bound is measured from message stamps where a stamp exists and keeps the slack it needs.

The session summary also lists the tests that took the most CPU (this process's and the node
processes' it waited for, setup to teardown), each with the test process's own share (a probe's,
a fit's in the test): on a shared machine CPU-s are the figure to compare.

``make test`` runs every marker: the ``ros`` tests on ``DDS_WORKERS`` workers (default 2), and beside them, under nice,
the tests neither ``ros`` nor ``timing`` on parallel pytest-xdist workers; then the ``timing``
tests one at a time, alone. ``make test-fast`` is ``-m "not ros and not slow"``. Under xdist each
worker keeps its own fault tally; it sends it with its output and the tally here is their sum.
"""

from __future__ import annotations

import os
import resource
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


SLOW_SECONDS = 3.0  # s of a test's call phase, idle: above it a test is marked slow
UNMARKED_SLOW: list[tuple[float, str]] = []  # (s, test) neither ros nor slow, over SLOW_SECONDS
CPU_SHOWN = 15  # the session summary lists this many tests by CPU
CPU_SPENT: list[tuple[float, float, str]] = []  # (CPU-s, of which this process's, test): setup + call + teardown
_CPU_AT_START = pytest.StashKey[tuple[float, float]]()


def cpu_seconds() -> tuple[float, float]:
    """User + system CPU of this process, and of the children it has waited for (a test's nodes)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    item.stash[_CPU_AT_START] = cpu_seconds()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """``ros`` on every test that uses ``ros_domain``; ``slow`` and ``timing`` are written on tests."""
    for item in items:
        if "ros_domain" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.ros)


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    # On the process that reports (the xdist controller too): the CPU the worker measured rides on the report.
    spent = dict(report.user_properties)
    if "cpu_s" in spent:
        CPU_SPENT.append((spent["cpu_s"], spent["cpu_test_process_s"], report.nodeid))
    keywords = report.keywords
    if report.when == "call" and report.duration > SLOW_SECONDS and "ros" not in keywords and "slow" not in keywords:
        UNMARKED_SLOW.append((report.duration, report.nodeid))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Any:
    report = yield
    setattr(item, f"rep_{report.when}", report)
    if report.when == "teardown" and _CPU_AT_START in item.stash:  # the nodes a test started are reaped by now
        (own, children), (own_0, children_0) = cpu_seconds(), item.stash[_CPU_AT_START]
        report.user_properties.append(("cpu_s", own - own_0 + children - children_0))
        report.user_properties.append(("cpu_test_process_s", own - own_0))
    return report


class _WorkerTallies:
    """Under pytest-xdist each worker keeps its own tally: it sends it with its output, merged here."""

    @staticmethod
    def pytest_testnodedown(node: Any, error: object | None) -> None:
        sent = getattr(node, "workeroutput", {}).get("fjr_faults")
        if not sent:
            return
        faultkit = sys.modules["harness.faults"]
        for name in ("FED", "UNSAFE", "CHECKED"):
            getattr(faultkit, name).update(sent[name])
        for name, values in sent["MEASURED"].items():
            faultkit.MEASURED.setdefault(name, []).extend(values)


def pytest_configure(config: pytest.Config) -> None:
    if config.pluginmanager.hasplugin("xdist"):
        config.pluginmanager.register(_WorkerTallies(), "fjr_worker_tallies")


def pytest_sessionfinish(session: pytest.Session) -> None:
    workeroutput = getattr(session.config, "workeroutput", None)  # set on an xdist worker only
    faultkit = sys.modules.get("harness.faults")
    if workeroutput is not None and faultkit is not None:
        workeroutput["fjr_faults"] = {
            "FED": dict(faultkit.FED),
            "UNSAFE": dict(faultkit.UNSAFE),
            "CHECKED": dict(faultkit.CHECKED),
            "MEASURED": {name: list(values) for name, values in faultkit.MEASURED.items()},
        }


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Unmarked slow tests; the tests that took the most CPU; the fault tests' tally: bad inputs fed per
    kind, commands checked, unsafe seen."""
    for seconds, nodeid in sorted(UNMARKED_SLOW, reverse=True):
        terminalreporter.write_line(f"not marked slow, took {seconds:.1f} s: {nodeid}")
    if CPU_SPENT:
        # CPU, not wall: it does not grow with the load beside the run (collection and start-up not included).
        total = sum(seconds for seconds, _, _ in CPU_SPENT)
        own = sum(seconds for _, seconds, _ in CPU_SPENT)
        terminalreporter.write_line(
            f"CPU in the tests: {total:.1f} s over {len(CPU_SPENT)} tests ({own:.1f} s in the test processes, "
            "the rest in the processes they started); the most (the test process's share):"
        )
        for seconds, share, nodeid in sorted(CPU_SPENT, reverse=True)[:CPU_SHOWN]:
            terminalreporter.write_line(f"  {seconds:6.1f} s ({share:5.1f})  {nodeid}")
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
