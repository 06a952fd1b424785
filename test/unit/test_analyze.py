"""fjr analyze on bags written as ros2 bag record would (rosbags' Writer, sqlite3 and MCAP): metrics
against values computed here from the raw messages, missing topics, bad bags, figures."""

import json
import math

import numpy as np
import pytest
from harness.bags import STEPS, assert_metrics_match, fjr, independent_metrics, run_bag
from harness.lockstep_publisher import run_values


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_metrics_match_the_raw_messages(tmp_path, storage):
    bag = run_bag(tmp_path / "run", storage=storage)
    # One run as a user runs it (a new process on the installed package); the rest in-process.
    got = json.loads(fjr("analyze", bag, "--json", process=storage == "sqlite3").stdout)
    expected = independent_metrics(bag)
    assert set(expected) == {
        "rms_error", "max_abs_error", "settling_time", "peak_effort", "rms_effort",
        "f_error_rms", "f_error_max", "m_error_rms", "m_error_max",
    }  # fmt: skip
    assert_metrics_match(got, expected)
    assert got["missing_topics"] == [] and got["samples"] == STEPS
    # The run's own numbers: |e| <= 0.2 exp(-8 t) + 1e-3 stays within 1e-2 rad after ln(0.2/0.009)/8 = 0.39 s.
    assert got["max_abs_error"] == pytest.approx(0.2, rel=1e-9)
    assert 0.2 < got["settling_time"] < 0.39
    assert got["m_error_max"] == pytest.approx(0.2 * 2500.0, rel=1e-9)


def test_records_of_two_layout_versions_out_of_order(tmp_path):
    bag = run_bag(tmp_path / "run", steps=500, mixed=True)
    got = json.loads(fjr("analyze", bag, "--json").stdout)
    assert got["samples"] == 500
    assert_metrics_match(got, independent_metrics(bag))
    assert got["max_abs_error"] == pytest.approx(0.2, rel=1e-9)  # e(0), now the last message of the bag
    in_order = json.loads(fjr("analyze", run_bag(tmp_path / "in_order", steps=500), "--json").stdout)
    assert got["settling_time"] == in_order["settling_time"] is not None  # computed in stamp order


def test_window_and_band(tmp_path):
    bag = run_bag(tmp_path / "run")
    got = json.loads(fjr("analyze", bag, "--json", "--window", "0.5", "1.2", "--band", "0.05").stdout)
    assert got["window"] == [0.5, 1.2] and got["samples"] == 701
    assert_metrics_match(got, independent_metrics(bag, window=(0.5, 1.2), band=0.05))
    assert got["settling_time"] == pytest.approx(0.5)  # already inside 0.05 rad at the window start
    never = json.loads(fjr("analyze", bag, "--json", "--band", "1e-5").stdout)
    assert never["settling_time"] is None  # the 1e-3 rad ripple never fits into 1e-5 rad


def test_a_bag_without_some_topics_gives_what_it_can(tmp_path):
    bag = run_bag(tmp_path / "run", storage="mcap", topics=("/joint_states", "/joint_commands"), steps=300)
    out = fjr("analyze", bag, "--json")
    got = json.loads(out.stdout)
    assert got["missing_topics"] == ["fjr_controller/state", "fjr_plant_sim/ground_truth"]
    assert got["rms_error"] is None and got["f_error_rms"] is None
    u = [run_values(k)["u"] for k in range(300)]
    assert got["peak_effort"] == pytest.approx(max(abs(x) for x in u), rel=1e-12)
    table = fjr("analyze", bag).stdout
    assert "n/a (needs fjr_controller/state)" in table and "missing topics: fjr_controller/state" in table


def corrupt_sqlite(bag):
    db = next(bag.glob("*.db3"))
    db.write_bytes(b"not a database" * 100)


def truncate_mcap(bag):
    f = next(bag.glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing", "does not exist"),
        ("empty_dir", "is not a rosbag2 folder"),
        ("corrupt_db3", "cannot read bag"),
        ("truncated_mcap", "cannot read bag"),
        ("bad_metadata", "cannot read bag"),
        ("no_known_topics", "has no messages on any of"),
    ],
)
def test_a_bad_bag_gives_one_line_and_exit_2(tmp_path, case, message):
    bag = tmp_path / "bag"
    if case == "empty_dir":
        bag.mkdir()
    elif case == "corrupt_db3":
        corrupt_sqlite(run_bag(bag, steps=10))
    elif case == "truncated_mcap":
        truncate_mcap(run_bag(bag, storage="mcap", steps=200))
    elif case == "bad_metadata":
        run_bag(bag, steps=10)
        (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    elif case == "no_known_topics":
        run_bag(bag, topics=("/other/joint_chatter",), steps=5)
    out = fjr("analyze", bag, "--json", check=False)
    assert out.returncode == 2, (out.stdout, out.stderr)
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fjr: error: ") and message in lines[0], out.stderr


@pytest.mark.slow
def test_figures_are_written(tmp_path):
    adaptive = run_bag(tmp_path / "asmc", steps=400)
    baseline = run_bag(tmp_path / "pi", storage="mcap", steps=300)
    plots = tmp_path / "figs"
    got = json.loads(
        fjr("analyze", adaptive, "--compare", baseline, "--labels", "adaptive", "PI", "--plots", plots, "--json").stdout
    )
    names = sorted(p.name for p in plots.iterdir())
    assert names == ["fig3_tracking.png", "fig4_f_estimate.png", "fig5_m_estimate.png", "fig6_error_compare.png"]
    assert sorted(got["plots"]) == sorted(str(plots / n) for n in names)
    assert got["compare"]["samples"] == 300
    import matplotlib.image

    for name in names:
        image = matplotlib.image.imread(plots / name)
        assert image.shape[0] >= 400 and image.shape[1] >= 700 and image.std() > 0.05, name  # not blank


def test_command_chatter_of_a_sine_and_of_clipped_steps():
    from fjr_control.analysis.metrics import command_chatter

    # A sine over whole periods: total variation 4 A per period, so 2 A w / pi per second.
    amplitude, w = 0.4, 5.0
    t = np.linspace(0.0, 4.0 * math.pi / w, 200001)
    got = command_chatter(t, amplitude * np.sin(w * t), np.zeros_like(t))
    assert got["u_total_variation_rate"] == pytest.approx(2.0 * amplitude * w / math.pi, rel=1e-6)
    assert got["clipped_share"] == 0.0
    flags = np.array([1.0, 0.0, 0.0, 1.0, np.nan])
    got = command_chatter(np.arange(5.0), np.array([0.0, 1.0, -1.0, 1.0, 2.0]), flags)
    assert got["u_total_variation_rate"] == pytest.approx((1.0 + 2.0 + 2.0 + 1.0) / 4.0)
    assert got["clipped_share"] == pytest.approx(0.5)  # the NaN flag is not a step
    assert command_chatter(t[:1], t[:1])["u_total_variation_rate"] is None


def test_analyze_reports_the_command_chatter(tmp_path):
    bag = run_bag(tmp_path / "run")
    got = json.loads(fjr("analyze", bag, "--json").stdout)
    values = [run_values(k) for k in range(STEPS)]
    u = np.array([v["u"] for v in values])
    t = np.array([v["t"] for v in values])
    assert got["u_total_variation_rate"] == pytest.approx(np.sum(np.abs(np.diff(u))) / (t[-1] - t[0]), rel=1e-9)
    assert got["clipped_share"] == 0.0
    text = fjr("analyze", bag).stdout
    assert "command total variation rate" in text and "share of clipped steps" in text
