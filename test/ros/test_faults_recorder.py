"""The recorder's fault handling: a disk that fills up after part of the run is recorded gives one error line and
exit 1, and the part already written stays readable (the recording tests cover an unwritable path and a
disk full from the first file)."""

from __future__ import annotations

import pytest
import yaml
from harness.faults import FED
from harness.launch import wait_for
from harness.recording import (
    TOPICS,
    assert_one_write_error_line,
    check_metadata,
    read_bag,
    start_publisher,
    start_size_limited_recorder,
)


def test_a_disk_full_mid_run_keeps_what_was_written(launcher, tmp_path):
    # RLIMIT_FSIZE stands in for a full disk (EFBIG past it): the first bag file, a short run,
    # stays below it; the next one, at about 1 kHz, outgrows it within its split period.
    steps = 100
    bag = tmp_path / "run"
    recorder = start_size_limited_recorder(launcher, bag, limit=300_000, split_period=1.0)
    first = start_publisher(launcher, steps)
    wait_for(lambda: f"published {steps}" in first.output, timeout=60.0, what="the first part published")

    def closed():
        meta = bag / "metadata.yaml"
        return meta.exists() and yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]["message_count"]

    wait_for(lambda: closed() == 4 * steps, timeout=30.0, what="the first part closed into the bag")
    start_publisher(launcher, 0, "--forever")
    FED["recorder disk full mid-run"] += 1
    assert recorder.wait(timeout=60.0) == 1
    assert_one_write_error_line(recorder, bag)
    check_metadata(bag, "sqlite3")
    counts, stamps = read_bag(bag)  # readable as it is
    # Every message of the first part, then a gap-free prefix of the second (files closed before
    # the disk filled up); only the file being written when it did is lost.
    assert set(counts) == set(TOPICS)
    for topic in TOPICS:
        later = counts[topic] - steps
        assert later >= 0
        expected = [1_700_000_000 * 10**9 + k * 10**6 for k in [*range(steps), *range(later)]]
        assert sorted(stamps[topic]) == sorted(expected), topic


@pytest.mark.parametrize(
    ("param", "words"),
    [
        ("storage:=foo", "storage must be one of sqlite3, mcap"),
        ("split_period:=0.0", "split_period must be > 0"),
        ("topics:=['a b']", "is not a valid topic name"),
    ],
)
def test_bad_recorder_parameters_give_one_line_and_no_bag(launcher, tmp_path, param, words):
    bag = tmp_path / "bag"
    recorder = launcher.start("fjr_recorder", "--ros-args", "-p", f"output:={bag}", "-p", param)
    FED["recorder parameter"] += 1
    assert recorder.wait(60.0) == 1, recorder.output
    errors = [line for line in recorder.output.splitlines() if "error" in line]
    assert len(errors) == 1 and words in errors[0], recorder.output
    assert "Traceback" not in recorder.output
    assert not bag.exists()
