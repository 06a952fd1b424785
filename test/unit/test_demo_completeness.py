"""fjr demo's check that a bag holds every state the sim published (runs.py and report.py, no DDS)."""

from pathlib import Path

from fjr_control.bag.writer import BagWriter
from fjr_control.demo.report import _completeness
from fjr_control.demo.runs import RunRecord, bag_counts, sim_states_published

DONE = (
    '[INFO] [1797722373.213145761] [fjr_plant_sim]: lockstep: done at t = 4 s; {"states": 40001, "lost": 0, '
    '"commands": 40001, "stale": 10, "resends": 10, "periods_per_s": 202.4}'
)


def test_the_sims_published_states_are_read_from_its_last_done_line():
    log = "\n".join(["[INFO] lockstep rig, period 0.0001 s", DONE, '[INFO] stopping; {"states": 40001}'])
    assert sim_states_published(log) == 40001
    assert sim_states_published(DONE.replace('40001, "lost', '12, "lost')) == 12


def test_no_done_line_or_a_garbled_one_is_unknown_not_an_error():
    assert sim_states_published("") is None
    assert sim_states_published("[ERROR] lockstep: no command stamped t = 0.1 s within lockstep_timeout") is None
    assert sim_states_published("lockstep: done at t = 4 s; {broken") is None
    assert sim_states_published('lockstep: done at t = 4 s; {"lost": 0}') is None


def _record(states):
    return RunRecord("asmc", Path("bags/asmc"), 1.0, 3, sim_states=states)


def test_a_bag_short_of_the_published_states_is_reported_incomplete():
    metrics = {"asmc": {"whole": {"samples": 39181}}}
    assert _completeness(metrics, _record(40001)).startswith("INCOMPLETE: 39181 controller records for 40001")
    complete = {"asmc": {"whole": {"samples": 40001}}}
    assert "INCOMPLETE" not in _completeness(complete, _record(40001))
    assert "unknown" in _completeness(complete, _record(None))
    assert "unknown" in _completeness({}, _record(40001))


def test_the_bag_counts_are_what_the_recorder_has_committed_while_it_still_writes(tmp_path):
    writer = BagWriter(tmp_path / "bag", storage="sqlite3")
    writer.open()
    states = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState", qos=[])
    records = writer.add_topic("/fjr_controller/state", "std_msgs/msg/Float64MultiArray", qos=[])
    for k in range(3):
        writer.write(states, k, b"\x00\x01\x00\x00")
    writer.write(records, 0, b"\x00\x01\x00\x00")
    writer.sync()
    writer.write(states, 3, b"\x00\x01\x00\x00")  # written, not committed: not counted yet
    assert bag_counts(tmp_path / "bag") == {"/joint_states": 3, "/fjr_controller/state": 1}
    writer.close()
    assert bag_counts(tmp_path / "bag") == {"/joint_states": 4, "/fjr_controller/state": 1}
    assert bag_counts(tmp_path / "no_bag") == {}
