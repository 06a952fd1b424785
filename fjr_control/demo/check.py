"""The demo's DDS check: a short lockstep run over DDS against the offline loop's first steps.

The demo's figures come from the offline closed loop (offline.py). To show that they are what the
nodes give, it also runs the first ``--dds-check`` seconds of each experiment through the three
node processes over DDS (runs.py) and compares their bag with the offline bag, message by message
(matched by topic and stamp) and field by field: every value must agree to ``RTOL`` relative.
Anything else (a field that differs, a step missing from either bag) is a :class:`DdsCheckError`
with one line naming the first difference. No rclpy here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from fjr_control import wire
from fjr_control.analysis.bagdata import open_bag
from fjr_control.demo.errors import DdsCheckError

RTOL = 1e-9
"""Relative agreement of every field: the two loops run the same code, in the same order, on the same stamps."""


@dataclass(frozen=True)
class Topic:
    """One recorded topic of a run: its field names and, by stamp (ns), the values of its first message."""

    fields: tuple[str, ...]
    by_stamp: dict[int, tuple[float, ...]]


def read_topics(bag: Path, *, until_ns: Mapping[str, int] | None = None) -> dict[str, Topic]:
    """Every run topic of ``bag`` (wire.RUN_TOPICS) as :class:`Topic`; ``until_ns``: the last stamp of each.

    A stamp seen twice (a state the sim resent at start-up, and the controller's answer to it)
    keeps its first message: the bag's order is the order of reception.
    """
    topics: dict[str, Topic] = {}
    with open_bag(bag) as reader:
        connections = [c for c in reader.connections if c.topic.lstrip("/") in wire.RUN_TOPICS]
        states, records = wire.JointStateReader(), wire.RecordReader()
        # The offline bag's time is the rig's time, never before a message's stamp: the rest can be left unread.
        stop = None if until_ns is None else max(until_ns.values(), default=-1) + 1
        for connection, _, raw in reader.messages(connections=connections, stop=stop):
            name = connection.topic.lstrip("/")
            if wire.TYPES[name] == wire.JOINT_STATE_TYPE:
                msg = states.read(raw)
                stamp, row = wire.stamp_ns(msg.sec, msg.nanosec), msg.named_values()
            else:
                record = records.read(raw)
                row = wire.Layout.unpack(record.dim[0][0], record.data)
                stamp = wire.stamp_ns(int(row["stamp_sec"]), int(row["stamp_nanosec"]))
            fields, values = tuple(row), tuple(row.values())
            if until_ns is not None and stamp > until_ns.get(name, -1):
                continue
            topic = topics.setdefault(name, Topic(fields, {}))
            if fields != topic.fields:
                raise DdsCheckError(f"DDS check: {name} in {bag} changes its fields at t = {stamp * 1e-9:.6g} s")
            topic.by_stamp.setdefault(stamp, values)
    return topics


def _differs(a: float, b: float, rtol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return not (math.isnan(a) and math.isnan(b))  # NaN where both have none (f_hat in pi mode)
    return not (a == b or abs(a - b) <= rtol * max(abs(a), abs(b)))


def compare_topics(dds: Mapping[str, Topic], offline: Mapping[str, Topic], *, rtol: float = RTOL) -> int:
    """The number of states compared; DdsCheckError at the first message or field that differs.

    Both runs must hold the same stamps on every run topic, each with the same fields, and every
    value must agree to ``rtol`` relative (values that are both exactly zero agree).
    """
    for name in wire.RUN_TOPICS:
        if name not in dds or name not in offline:
            where = "the DDS run" if name not in dds else "the offline loop"
            raise DdsCheckError(f"DDS check: {where} recorded no {name}")
        a, b = dds[name], offline[name]
        if a.fields != b.fields:
            raise DdsCheckError(f"DDS check: {name} has fields {a.fields} over DDS, {b.fields} offline")
        if a.by_stamp.keys() != b.by_stamp.keys():
            only = sorted(a.by_stamp.keys() ^ b.by_stamp.keys())
            side = "over DDS" if only[0] in a.by_stamp else "offline"
            raise DdsCheckError(
                f"DDS check: {name}: {len(only)} stamps in one run only, the first t = {only[0] * 1e-9:.6g} s "
                f"(only {side}; {len(a.by_stamp)} messages over DDS, {len(b.by_stamp)} offline)"
            )
        for stamp in sorted(a.by_stamp):
            for field, x, y in zip(a.fields, a.by_stamp[stamp], b.by_stamp[stamp], strict=True):
                if _differs(x, y, rtol):
                    raise DdsCheckError(
                        f"DDS check: {name} {field} at t = {stamp * 1e-9:.6g} s is {x!r} over DDS and {y!r} "
                        f"offline (more than {rtol:g} relative)"
                    )
    return len(dds[wire.JOINT_STATES].by_stamp)


def check_bags(dds_bag: Path, offline_bag: Path, *, states: int, rtol: float = RTOL) -> int:
    """The ``states`` states of the DDS run's bag, equal to the offline bag's first steps; DdsCheckError otherwise.

    A DDS bag with fewer states than the run published is an error too: its last steps went unchecked.
    """
    dds = read_topics(dds_bag)
    have = len(dds[wire.JOINT_STATES].by_stamp) if wire.JOINT_STATES in dds else 0
    if have != states:
        raise DdsCheckError(f"DDS check: the bag {dds_bag} holds {have} of the run's {states} states")
    last = {name: max(topic.by_stamp) for name, topic in dds.items() if topic.by_stamp}
    return compare_topics(dds, read_topics(offline_bag, until_ns=last), rtol=rtol)


def dds_check_line(checked: Mapping[str, int], *, rtol: float = RTOL) -> str:
    """The check's result in one line: ``DDS check: N steps over DDS equal the offline loop to 1e-9 (...)``."""
    each = ", ".join(f"{mode} {count}" for mode, count in checked.items())
    return f"DDS check: {sum(checked.values())} steps over DDS equal the offline loop to {_power(rtol)} ({each})"


def _power(value: float) -> str:
    """1e-09 as 1e-9."""
    mantissa, _, exponent = f"{value:.0e}".partition("e")
    return f"{mantissa}e{int(exponent)}"
