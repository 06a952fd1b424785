"""A recorder started before the run holds the run from its first state, whatever order recorder,
controller and sim start in.

"Before the run" here: the recorder matches the recorded writers before each has published 10000
messages (wire.PUBLISH_QOS: the transient-local history it is then sent). The lockstep orders do not
wait for any matching between the processes; the last test starts the recorder while a realtime
sim and its controller are already running.
"""

from __future__ import annotations

import math
import re
import signal
import time

import yaml
from harness.launch import PREFIX, wait_for
from harness.probe import Probe
from harness.recording import read_bag, start_recorder

from fjr_control.analysis.bagdata import read_run
from fjr_control.wire import seconds_ns, stamp_ns

PAPER = str(PREFIX / "share" / "fjr_control" / "config" / "paper.yaml")
REALTIME = str(PREFIX / "share" / "fjr_control" / "config" / "realtime_1khz.yaml")
PERIOD = 1e-4  # config/paper.yaml
# 0.8 s of the paper's run, states stamped 0 .. STEPS periods: within the writers' 10000-message
# history, and long enough (about 4 s of lockstep) to outlast a slow discovery: at 0.2 s the sim
# once ran its whole run and exited 3 s before the recorder had discovered it.
STEPS = 8000
# The sim started first: the recorder has its writers before the run starts (the test waits for
# that), so the sim waits at its end for the recorder's acknowledgements and no discovery is to be
# outlasted; the controller's writers it matches later, within their history. 0.2 s is enough.
STEPS_SIM_FIRST = 2000
TOPICS = ("/joint_states", "/joint_commands", "/fjr_controller/state", "/fjr_plant_sim/ground_truth")


def synced_counts(bag):
    """Messages per topic in the bag as it is on disk now (metadata.yaml, rewritten at every sync)."""
    meta = bag / "metadata.yaml"
    if not meta.exists():
        return {}
    info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}


def every(seconds, condition):
    """``condition`` evaluated at most once every ``seconds`` (False in between).

    spin_until evaluates its condition after each message it takes: reading the bag's metadata that
    often (one YAML parse a message) left the witness seconds behind a 1000 messages/s run, and the
    sim, which waits 5 s at exit for its readers, exited before the witness had every state.
    """
    last = [-math.inf]

    def check():
        now = time.monotonic()
        if now - last[0] < seconds:
            return False
        last[0] = now
        return condition()

    return check


def assert_whole_lockstep_run(bag, steps):
    """Every topic holds every state stamp 0 .. steps (resends and the final zero may repeat one),
    the first joint_states message is the first state, and the controller's first record is t = 0."""
    counts, stamps = read_bag(bag)
    expected = {k * seconds_ns(PERIOD) for k in range(steps + 1)}
    assert set(counts) == set(TOPICS)
    for topic in TOPICS:
        assert set(stamps[topic]) == expected, (topic, len(expected - set(stamps[topic])), min(stamps[topic]))
    assert stamps["/joint_states"][0] == 0  # in receive order: the history came first
    assert len(stamps["/fjr_controller/state"]) == steps + 1  # one record per law step, none twice
    run = read_run(bag)
    assert run.state is not None and run.state.stamp_ns[0] == 0 and run.state.columns["t"][0] == 0.0


def lockstep_sim(launcher, steps, *extra):
    return launcher.start(
        "fjr_plant_sim", "--ros-args", "--params-file", PAPER, "-p", f"duration:={steps * PERIOD}", *extra
    )


def controller(launcher, *extra):
    return launcher.start("fjr_controller", "--ros-args", "--params-file", PAPER, *extra)


def finish(launcher, sim, recorder, bag, minimum):
    """The sim ran to its end; stop the recorder once its synced bag has ``minimum`` messages a topic."""
    assert sim.wait(120.0) == 0, sim.output
    wait_for(
        lambda: all(synced_counts(bag).get(t, 0) >= minimum.get(t, 0) for t in TOPICS),
        timeout=60.0,
        what=f"the recorder to have the whole run (has {synced_counts(bag)})",
    )
    assert recorder.stop(signal.SIGINT) == 0, recorder.output


def test_recorder_first_then_controller_then_sim(launcher, tmp_path):
    bag = tmp_path / "run"
    recorder = start_recorder(launcher, bag, "-p", "split_period:=0.2")
    wait_for(lambda: "recording" in recorder.output, timeout=60.0, what="the recorder up")
    controller(launcher)
    sim = lockstep_sim(launcher, STEPS)  # no wait: the sim starts as soon as the controller matches it
    finish(launcher, sim, recorder, bag, dict.fromkeys(TOPICS, STEPS + 1))
    assert_whole_lockstep_run(bag, STEPS)


def test_sim_then_recorder_then_controller_last(launcher, tmp_path):
    bag = tmp_path / "run"
    sim = lockstep_sim(launcher, STEPS_SIM_FIRST)
    recorder = start_recorder(launcher, bag, "-p", "split_period:=0.2")
    # The recorder has the sim's topics (the sim waits for a controller); the controller's writers it
    # can only discover once the controller is up, by which time the sim may have run ahead.
    wait_for(
        lambda: all(
            f"{topic}: recording" in recorder.output for topic in ("/joint_states", "/fjr_plant_sim/ground_truth")
        ),
        timeout=60.0,
        what="the sim discovered",
    )
    controller(launcher)
    finish(launcher, sim, recorder, bag, dict.fromkeys(TOPICS, STEPS_SIM_FIRST + 1))
    assert_whole_lockstep_run(bag, STEPS_SIM_FIRST)


def test_recorder_started_while_a_realtime_run_is_under_way(launcher, ros_context, tmp_path):
    """The recorder comes 200 steps into a realtime run (250 Hz: a loaded 2-core machine starves a 1 kHz
    one); the sim is stopped once the recorder has caught up, within the 10000-message history (asserted:
    the premise of the test)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from fjr_control.ros.wire import topic_class

    witness = Probe(ros_context, "witness")  # a transient-local keep-all reader of its own, up before the nodes
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    # Raw bytes: the witness must not starve the recorder of CPU on a loaded machine.
    seen = {topic: witness.record(topic, topic_class(topic.lstrip("/")), qos=qos, raw=True) for topic in TOPICS}
    try:
        # The 1 kHz gains at 250 Hz on a loaded machine may clip: the run is about the recorder, so the
        # saturation watchdog (which would stop the records) is off.
        launcher.start("fjr_controller", "--ros-args", "--params-file", REALTIME, "-p", "saturation_disarm:=0.0")
        sim = launcher.start(
            "fjr_plant_sim", "--ros-args", "--params-file", REALTIME, "-p", "duration:=0.0", "-p", "period:=0.004"
        )
        witness.spin_until(lambda: len(seen["/fjr_controller/state"]) >= 200, timeout=60.0, what="200 steps of the run")
        bag = tmp_path / "run"
        recorder = start_recorder(launcher, bag, "-p", "split_period:=0.2")
        # Caught up with the sim's history to within 500 states, or 9000 states gone: the run
        # ends (the sim waits 5 s at exit for a reader still catching up).
        witness.spin_until(
            every(
                0.25,
                lambda: (
                    len(seen["/joint_states"]) >= 9000
                    or all(
                        synced_counts(bag).get(t, 0) >= len(seen[t]) - 500 > 0
                        for t in ("/joint_states", "/fjr_plant_sim/ground_truth")
                    )
                ),
            ),
            timeout=120.0,
            what="the recorder to catch up with the sim's history",
        )
        sim.send_signal(signal.SIGINT)  # the witness spins meanwhile: the sim waits for its readers' acks
        witness.spin_until(lambda: not sim.running(), timeout=30.0, what="the sim to stop")
        assert sim.wait(5.0) == 0, sim.output
        published = int(re.findall(r'"states": (\d+)', sim.output)[-1])
        assert published < 10_000, f"the recorder matched only after {published} states, beyond the history"
        witness.spin_until(lambda: len(seen["/joint_states"]) >= published, timeout=30.0, what="every state")
        # The controller may answer the last states after that: wait until the synced bag and the
        # witness (still spinning) agree on every topic's count, then close the bag.
        try:
            witness.spin_until(
                lambda: all(synced_counts(bag).get(t, 0) == len(seen[t]) for t in TOPICS),
                timeout=60.0,
                what="the recorder to have what the witness has",
            )
        except TimeoutError as exc:
            have = {t: (synced_counts(bag).get(t, 0), len(seen[t])) for t in TOPICS}
            raise AssertionError(f"(bag, witness) counts differ: {have}") from exc
        assert recorder.stop(signal.SIGINT) == 0, recorder.output
    finally:
        witness.close()
    counts, stamps = read_bag(bag)
    assert counts["/joint_states"] == published  # every state the sim published, from its first
    from fjr_control.wire import decode_float64_multiarray, decode_joint_state

    def stamp_of(topic, raw):
        if "joint" in topic:
            msg = decode_joint_state(raw)
            return stamp_ns(msg.sec, msg.nanosec)
        data = decode_float64_multiarray(raw).data
        return stamp_ns(int(data[0]), int(data[1]))

    for topic in TOPICS:  # the witness and the bag hold the same messages
        assert sorted(stamps[topic]) == sorted(stamp_of(topic, m) for m in seen[topic]), topic
    run = read_run(bag)
    assert run.state is not None and run.state.columns["t"][0] == 0.0  # the controller's first step
    first_command = min(stamps["/joint_commands"])
    assert run.state.stamp_ns[0] == first_command


def test_a_volatile_publisher_is_recorded_volatile(launcher, tmp_path):
    """A rig driver that offers volatile: the recorder asks volatile (a transient-local reader would not match)."""
    from harness.recording import start_publisher

    bag = tmp_path / "run"
    recorder = start_recorder(launcher, bag)
    publisher = start_publisher(launcher, 50)
    wait_for(lambda: "published 50" in publisher.output, timeout=60.0, what="the messages acknowledged")
    assert recorder.stop(signal.SIGINT) == 0
    counts, _ = read_bag(bag)
    assert counts == dict.fromkeys(TOPICS, 50)
    assert "volatile" in recorder.output and "transient local" not in recorder.output
