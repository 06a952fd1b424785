"""Cost of building one fjr_controller/state record: wire's packer against the hand-written tuple.

The baseline is what controller_node.py did before the wire module: a tuple
of the 23 values in field order, written out by hand, into an array('d').
The packer of fjr_control/wire.py is built once from the layout's field
list and each field's source; the keyword packer (each value passed by
name, as a generic ``pack_into(**values)`` would) is shown for comparison.
Prints nanoseconds per record, best of REPEAT runs, and the ratios.

    .venv/bin/python bench/record_pack.py
"""

from __future__ import annotations

import array
import timeit
from types import SimpleNamespace

from fjr_control.wire import CONTROLLER_STATE_LAYOUT, pack_controller_state

REPEAT = 15
NUMBER = 50_000


def best_ns(stmts):
    """Best ns per call of each statement, the statements timed in turn within each repeat (same load)."""
    best = [float("inf")] * len(stmts)
    for _ in range(REPEAT):
        for i, stmt in enumerate(stmts):
            best[i] = min(best[i], timeit.timeit(stmt, number=NUMBER) / NUMBER * 1e9)
    return best


def main() -> None:
    stamp = SimpleNamespace(sec=1_700_000_000, nanosec=123_456_789)
    out = SimpleNamespace(
        t=0.5, dt=1e-4, yd=(1.0, 2.0, 3.0, 4.0, 5.0), e=(-1.0, -2.0, -3.0, -4.0), s=0.25, ebar=0.125,
        f_hat=7.0, m_hat=8.0, u=9.0, u_raw=10.0, u_robust=11.0, saturated=False,
    )  # fmt: skip
    y, mode = 0.75, 0.0

    def by_hand():
        yd, e = out.yd, out.e
        return array.array(
            "d",
            (
                stamp.sec, stamp.nanosec, out.t, out.dt, yd[0], yd[1], yd[2], yd[3], yd[4], y,
                e[0], e[1], e[2], e[3], out.s, out.ebar, out.f_hat, out.m_hat, out.u, out.u_raw,
                out.u_robust, 1.0 if out.saturated else 0.0, mode,
            ),
        )  # fmt: skip

    fields = CONTROLLER_STATE_LAYOUT.fields
    index = {name: i for i, name in enumerate(fields)}

    def by_keyword(**values):
        record = array.array("d", bytes(8 * len(fields)))
        for name, value in values.items():
            record[index[name]] = value
        return record

    def keyword():
        yd, e = out.yd, out.e
        return by_keyword(
            stamp_sec=stamp.sec, stamp_nanosec=stamp.nanosec, t=out.t, dt=out.dt, yd=yd[0], yd1=yd[1], yd2=yd[2],
            yd3=yd[3], yd4=yd[4], y=y, e=e[0], e1=e[1], e2=e[2], e3=e[3], s=out.s, ebar=out.ebar, f_hat=out.f_hat,
            m_hat=out.m_hat, u=out.u, u_raw=out.u_raw, u_robust=out.u_robust, saturated=1.0 if out.saturated else 0.0,
            mode=mode,
        )  # fmt: skip

    def packer():
        return pack_controller_state(stamp, out, y, mode)

    assert by_hand() == packer() == keyword()
    base, *costs = best_ns([by_hand, packer, keyword])
    print(f"hand-written tuple (baseline)  {base:7.0f} ns/record")
    for name, cost in zip(("wire.pack_controller_state", "keyword pack_into"), costs, strict=True):
        print(f"{name:30s} {cost:7.0f} ns/record  ({cost / base:.2f} x baseline)")


if __name__ == "__main__":
    main()
