"""fjr_recorder as ros2 run starts it: a valid rosbag2 with every message (one file per run, or split
as an option), closed on SIGINT/SIGTERM, a bounded loss on SIGKILL, an existing output refused."""

import json
import signal

import pytest
from harness.bags import assert_metrics_match, fjr, independent_metrics
from harness.launch import wait_for
from harness.recording import (
    TOPICS,
    assert_one_write_error_line,
    check_metadata,
    read_bag,
    start_publisher,
    start_recorder,
    start_size_limited_recorder,
)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_every_message_is_recorded_and_the_bag_closed_on_a_signal(launcher, tmp_path, storage):
    # SIGINT and SIGTERM: two recorders of the same run side by side (the publisher waits for both),
    # each closed by its signal.
    count = 400
    bags = {sig: tmp_path / sig.name for sig in (signal.SIGINT, signal.SIGTERM)}
    recorders = {sig: start_recorder(launcher, bag, "-p", f"storage:={storage}") for sig, bag in bags.items()}
    publisher = start_publisher(launcher, count, "--subscribers", "2")
    wait_for(lambda: f"published {count}" in publisher.output, timeout=60.0, what="all messages acknowledged")
    for sig, recorder in recorders.items():
        assert recorder.stop(sig) == 0, (sig.name, recorder.log_path.read_text())
    expected = [1_700_000_000 * 10**9 + k * 10**6 for k in range(count)]
    for sig, bag in bags.items():
        info = check_metadata(bag, storage)
        counts, stamps = read_bag(bag)
        assert counts == {topic: count for topic in TOPICS}, sig.name
        assert info["message_count"] == 4 * count, sig.name
        for topic in TOPICS:  # every step once, none twice
            assert sorted(stamps[topic]) == expected, (sig.name, topic)
        # Round trip: fjr analyze on the recorded bag agrees with the metrics recomputed from its raw messages.
        metrics = json.loads(fjr("analyze", bag, "--json").stdout)
        assert metrics["missing_topics"] == [] and metrics["samples"] == count, sig.name
        assert_metrics_match(metrics, independent_metrics(bag))


def test_sigkill_loses_at_most_the_last_split_period(launcher, tmp_path):
    # One file per run (the default) and split every 1 s (max_bag_duration): both keep the bound. The
    # two recorders record the same run side by side (the publisher waits for both), killed together.
    split_period = 0.5
    options = {"one": (), "split": ("-p", "max_bag_duration:=1.0")}
    bags = {files: tmp_path / files for files in options}
    recorders = {
        files: start_recorder(launcher, bags[files], "-p", f"split_period:={split_period}", *extra)
        for files, extra in options.items()
    }
    publisher = start_publisher(launcher, 0, "--forever", "--subscribers", "2")
    wait_for(lambda: "published 3000" in publisher.output, timeout=60.0, what="3 s of publishing")
    for recorder in recorders.values():
        recorder.send_signal(signal.SIGKILL)
    for recorder in recorders.values():
        recorder.wait(timeout=10.0)
    published = max(int(line.split()[1]) for line in publisher.output.splitlines() if line.startswith("published"))
    publisher.stop()
    for files, bag in bags.items():
        info = check_metadata(bag, "sqlite3")  # readable as it is: no repair step
        counts, stamps = read_bag(bag)
        if files == "split":
            assert len(info["files"]) >= 2
        else:
            assert info["relative_file_paths"] == ["one_0.db3"]
        assert set(counts) == set(TOPICS), files
        # Recorded steps are a gap-free prefix of the run ...
        for topic in TOPICS:
            assert sorted(stamps[topic]) == [1_700_000_000 * 10**9 + k * 10**6 for k in range(len(stamps[topic]))]
        # ... missing at most what was published in the last split period (about 1 kHz), plus slack.
        recorded = min(len(s) for s in stamps.values())
        assert published - recorded <= 4 * split_period * 1000 + 500, (files, published, recorded)


def test_an_existing_output_is_refused(launcher, tmp_path):
    bag = tmp_path / "run"
    bag.mkdir()
    (bag / "keep.txt").write_text("precious")
    recorder = start_recorder(launcher, bag)
    assert recorder.wait(timeout=60.0) == 1
    errors = [line for line in recorder.output.splitlines() if "error" in line]
    assert errors == [f"fjr_recorder: error: output {bag} exists already; refusing to overwrite it"]
    assert "Traceback" not in recorder.output
    assert sorted(p.name for p in bag.iterdir()) == ["keep.txt"]


def test_an_unwritable_output_gives_one_line(launcher, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    recorder = start_recorder(launcher, blocker / "run")
    assert recorder.wait(timeout=60.0) == 1
    errors = [line for line in recorder.output.splitlines() if "error" in line]
    assert errors == [f"fjr_recorder: error: cannot create bag folder {blocker / 'run'}: Not a directory"]


def test_a_full_disk_ends_the_recorder_with_one_line_and_a_readable_bag(launcher, tmp_path):
    bag = tmp_path / "run"
    # 300 kB per file: the first open file outgrows it within its split period.
    recorder = start_size_limited_recorder(launcher, bag, limit=300_000, split_period=30.0)
    start_publisher(launcher, 0, "--forever")
    assert recorder.wait(timeout=60.0) == 1
    assert_one_write_error_line(recorder, bag)
    check_metadata(bag, "sqlite3")
    counts, _ = read_bag(bag)  # the file being written is lost, the bag itself stays valid
    assert sum(counts.values()) == 0
