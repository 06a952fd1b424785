"""Process settings: CPU lists are checked once, and what the OS refuses is reported, not fatal."""

import os
import subprocess
import sys

import pytest

from fjr_control.core.errors import InvalidArgumentError
from fjr_control.parameters import CONTROLLER_SPECS, RECORDER_SPECS, SIM_SPECS, ProcessSettings, process_settings
from fjr_control.ros.process import FULL_COLLECTION_EVERY


@pytest.mark.parametrize(
    ("text", "cpus"), [("", ()), ("1", (1,)), ("0,1", (0, 1)), ("0-3", (0, 1, 2, 3)), ("3, 1-2", (1, 2, 3))]
)
def test_cpu_lists(text, cpus):
    assert process_settings({"cpu_affinity": text}).cpus == cpus


@pytest.mark.parametrize("text", ["a", "1-", "-1", "1,,x", "0.5"])
def test_a_bad_cpu_list_is_refused_with_one_line(text):
    with pytest.raises(InvalidArgumentError, match="cpu_affinity") as info:
        process_settings({"cpu_affinity": text})
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("values", [{"sched_priority": 100}, {"sched_priority": -1}, {"executor": "multi"}])
def test_out_of_range_process_values_are_refused(values):
    with pytest.raises(InvalidArgumentError):
        process_settings(values)


def test_every_node_has_the_process_parameters_read_only():
    for table in (CONTROLLER_SPECS, SIM_SPECS, RECORDER_SPECS):
        specs = {spec.name: spec for spec in table}
        for name in ("executor", "cpu_affinity", "sched_priority"):
            assert specs[name].read_only and specs[name].description


CHILD = """
import os, sys, threading
from fjr_control.parameters import ProcessSettings
from fjr_control.ros import process
# A thread started before the settings, as the middleware's are: it must get them too.
started, stop = threading.Event(), threading.Event()
def other():
    started.tid = threading.get_native_id()
    started.set()
    stop.wait()
thread = threading.Thread(target=other)
thread.start()
started.wait(10)
settings = ProcessSettings(cpu_affinity=sys.argv[1], sched_priority=int(sys.argv[2]))
refused = process.apply(settings)
tid = started.tid
assert tid in process.threads() and threading.get_native_id() in process.threads()
seen = [(sorted(os.sched_getaffinity(t)), os.sched_getscheduler(t)) for t in (0, tid)]
stop.set()
thread.join()
assert seen[0] == seen[1], seen  # the other thread got what this one got
print(repr((refused, *seen[0], process.describe(settings, refused))))
"""


def child(cpus: str, priority: int):
    """Applied in a child process: a SCHED_FIFO test process must not compete with the suite."""
    out = subprocess.run([sys.executable, "-c", CHILD, cpus, str(priority)], capture_output=True, text=True, check=True)
    return eval(out.stdout.strip())  # our own repr of plain data


def test_affinity_applies_where_allowed_and_is_reported_where_not():
    allowed = sorted(os.sched_getaffinity(0))
    refused, cpus, _, text = child(str(allowed[0]), 0)
    assert refused == [] and cpus == [allowed[0]] and f"CPUs [{allowed[0]}]" in text
    refused, cpus, _, text = child("4095", 0)  # no machine here has CPU 4095
    assert len(refused) == 1 and "cpu_affinity '4095' refused" in refused[0]
    assert cpus == allowed and "running without" in text


def test_sched_fifo_applies_or_is_reported():
    refused, _, policy, text = child("", 1)
    if refused:
        assert "SCHED_FIFO priority 1 refused" in refused[0] and policy == os.SCHED_OTHER and "running without" in text
    else:
        assert policy == os.SCHED_FIFO and "SCHED_FIFO 1" in text


def test_defaults_ask_for_nothing():
    settings = ProcessSettings()
    assert settings.cpus == () and settings.sched_priority == 0 and settings.executor == "events"


FREEZE = """
import gc, weakref
import numpy
from fjr_control.ros import process  # rclpy with it: most of a node's start-up objects
class Cycle:
    pass
garbage = Cycle()
garbage.me = garbage
collected = weakref.ref(garbage)
del garbage  # unreachable, but only a collection frees a cycle
before = len(gc.get_objects())
frozen = process.freeze_heap()
print(repr((before, frozen, len(gc.get_objects()), collected() is None)))
"""


def test_freeze_heap_collects_first_then_leaves_the_collector_only_new_objects():
    out = subprocess.run([sys.executable, "-c", FREEZE], capture_output=True, text=True, check=True)
    before, frozen, after, collected = eval(out.stdout.strip())  # our own repr of plain data
    assert before > 10_000  # the start-up's objects (tens of thousands)
    assert frozen >= 0.9 * before  # out of the collector's reach ...
    assert after < 0.01 * before  # ... so a full collection visits almost nothing
    assert collected  # the cycle was collected before the freeze, not kept forever


COLLECTOR = """
import gc, weakref
from fjr_control.ros import process
class Cycle:
    pass
def cycle():
    c = Cycle()
    c.me = c
    return c
process.freeze_heap()
collector = process.GarbageCollector()
collector.take_over()
young = weakref.ref(cycle())  # garbage at once
junk = [cycle() for _ in range(5000)]  # far past the automatic threshold of 700
del junk
kept_by_automatic = young() is not None  # no automatic collection freed it
collector.collect()
young_freed = young() is None
old = cycle()
old_ref = weakref.ref(old)
collector.collect()  # old survives: promoted past the young generations
del old  # garbage now, in the old generation
for _ in range(process.FULL_COLLECTION_EVERY - 3):
    collector.collect()
before_full = old_ref() is not None
collector.collect()  # the FULL_COLLECTION_EVERY-th call
print(repr((gc.isenabled(), kept_by_automatic, young_freed, before_full, old_ref() is None, collector.calls)))
"""


def test_garbage_collector_takes_over_every_collection_and_frees_every_cycle_within_its_bound():
    out = subprocess.run([sys.executable, "-c", COLLECTOR], capture_output=True, text=True, check=True)
    enabled, kept, young_freed, before_full, old_freed, calls = eval(out.stdout.strip())  # our own repr
    assert not enabled  # no automatic collection inside a callback
    assert kept  # 5000 cycles allocated, and no collection started on its own
    assert young_freed  # a cycle of the young generations: freed by the next call
    assert before_full  # one promoted before it became garbage waits for the full collection ...
    assert old_freed  # ... which frees it
    assert calls == FULL_COLLECTION_EVERY
