"""Cost of publishing a step's fjr_controller/state record with no reader matched (recording from the run's start).

The controller and the sim used to skip the record (and the ground truth) while no reader was
matched. They now publish it on a transient-local, keep-last-10000 writer in any case, so that a
recorder that matches late is sent the run's first records. Timed in one process, in turn within
each repeat (same load), ns per step:

- ``skip``: the old rule when nothing reads: one ``get_subscription_count()`` and return;
- ``volatile``: pack and publish on a volatile keep-last-10000 writer (the old profile);
- ``transient local``: pack and publish on wire.PUBLISH_QOS (what the nodes do now).

Prints the best of REPEAT runs of NUMBER steps each, the spread (worst/best) and the extra cost of
``transient local`` against ``skip`` as a share of a 1 kHz and a 10 kHz period.

    .venv/bin/python bench/record_publish.py
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import rclpy
from std_msgs.msg import Float64MultiArray

from fjr_control import wire
from fjr_control.ros.wire import float64_record, qos_profile

REPEAT = 7
NUMBER = 20_000


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("record_publish_bench")
    stamp = SimpleNamespace(sec=1_700_000_000, nanosec=123_456_789)
    out = SimpleNamespace(
        t=0.5, dt=1e-4, yd=(1.0, 2.0, 3.0, 4.0, 5.0), e=(-1.0, -2.0, -3.0, -4.0), s=0.25, ebar=0.125,
        f_hat=7.0, m_hat=8.0, u=9.0, u_raw=10.0, u_robust=11.0, saturated=False,
    )  # fmt: skip
    record = float64_record(wire.CONTROLLER_STATE_LAYOUT)
    volatile = node.create_publisher(Float64MultiArray, "bench/volatile", qos_profile(wire.Qos(depth=10_000)))
    durable = node.create_publisher(Float64MultiArray, "bench/durable", qos_profile(wire.PUBLISH_QOS))

    def skip() -> None:
        if not volatile.get_subscription_count():
            return

    def publish(pub):  # type: ignore[no-untyped-def]
        def step() -> None:
            record.data = wire.pack_controller_state(stamp, out, 0.75, 0.0)
            pub.publish(record)

        return step

    variants = {"skip": skip, "volatile": publish(volatile), "transient local": publish(durable)}
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(REPEAT):
        for name, step in variants.items():
            started = time.perf_counter()
            for _ in range(NUMBER):
                step()
            times[name].append((time.perf_counter() - started) / NUMBER * 1e9)
    node.destroy_node()
    rclpy.shutdown()
    best = {name: min(values) for name, values in times.items()}
    for name, values in times.items():
        print(f"{name:>16}: {best[name]:8.0f} ns/step (spread {max(values) / min(values):.2f}x over {REPEAT} runs)")
    extra = best["transient local"] - best["skip"]
    print(f"transient local / volatile: {best['transient local'] / best['volatile']:.2f}")
    print(f"extra cost of publishing unmatched: {extra / 1e3:.1f} us/step = {extra / 1e6:.1%} of a 1 kHz period, "
          f"{extra / 1e5:.1%} of a 10 kHz period")  # fmt: skip


if __name__ == "__main__":
    main()
