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
    assert names == [
        "fig3_tracking.png", "fig4_f_estimate.png", "fig5_m_estimate.png", "fig6_error_compare.png", "fig7_command.png",
    ]  # fmt: skip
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


def test_estimate_errors_over_the_converged_window(tmp_path):
    bag = run_bag(tmp_path / "run")
    got = json.loads(fjr("analyze", bag, "--json", "--converged-from", "0.8").stdout)
    converged = got["converged"]
    assert got["converged_from"] == 0.8 and converged["window"] == [0.8, pytest.approx((STEPS - 1) * 1e-3)]
    expected = independent_metrics(bag, window=tuple(converged["window"]))
    for key in ("rms_error", "max_abs_error", "f_error_rms", "f_error_max", "m_error_rms", "m_error_max"):
        assert converged[key] == pytest.approx(expected[key], rel=1e-9), key
    # f_hat - f = 10 exp(-5 t): 10 over the whole run, 10 exp(-4) = 0.18 from 0.8 s on.
    assert got["f_error_max"] == pytest.approx(10.0, rel=1e-9)
    assert converged["f_error_max"] == pytest.approx(10.0 * math.exp(-4.0), rel=1e-6)
    assert "converged window [0.8, 1.499] s" in fjr("analyze", bag, "--converged-from", "0.8").stdout
    short = json.loads(fjr("analyze", run_bag(tmp_path / "short", steps=300), "--json").stdout)
    assert short["converged"] is None  # 0.3 s: the run ends before the converged window starts
    bad = fjr("analyze", bag, "--converged-from", "-1", check=False)
    assert bad.returncode == 2 and "--converged-from must be >= 0" in bad.stderr


def _estimated(k):
    """A law that used an estimate: its link angle 1e-4 rad off the measured one, its velocity 0.5 rad/s."""
    v = run_values(k)
    return {"e": v["e"] + 1e-4 * math.sin(50.0 * v["t"]), "e1": 0.5, "yd1": 0.0}


def test_estimated_state_is_read_against_the_measured_one(tmp_path):
    from fjr_control.analysis.bagdata import read_run
    from fjr_control.analysis.estimate import estimate_series

    assert estimate_series(read_run(run_bag(tmp_path / "measured", steps=200))) is None
    est = estimate_series(read_run(run_bag(tmp_path / "estimated", steps=200, state_overrides=_estimated)))
    assert est is not None
    values = [run_values(k) for k in range(200)]
    np.testing.assert_allclose(est.measured_angle, [v["y"] for v in values], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        est.estimated_angle - est.measured_angle, [1e-4 * math.sin(50.0 * v["t"]) for v in values], atol=1e-12
    )
    np.testing.assert_allclose(est.estimated_velocity, 0.5, atol=1e-12)
    # The measured velocity is joint_states' link entry, the true one the ground truth's x2: cos t in both.
    np.testing.assert_allclose(est.measured_velocity, [v["x2"] for v in values], atol=1e-12)
    np.testing.assert_allclose(est.true_velocity, [v["x2"] for v in values], atol=1e-12)
    np.testing.assert_allclose(est.true_angle, [v["y"] for v in values], atol=1e-12)


@pytest.mark.slow  # a whole report with its figures: 5.2 s of CPU measured
def test_report_of_any_run(tmp_path):
    bag = run_bag(tmp_path / "run", state_overrides=_estimated)
    report = tmp_path / "report"
    got = json.loads(fjr("analyze", bag, "--report", report, "--labels", "rig", "--json").stdout)
    names = sorted(p.name for p in report.iterdir())
    assert names == [
        "fig3_tracking.png", "fig4_f_estimate.png", "fig5_m_estimate.png", "fig7_command.png",
        "fig8_state_estimate.png", "metrics.json", "report.md",
    ]  # fmt: skip
    assert sorted(got["plots"]) == sorted(str(report / n) for n in names)
    text = (report / "report.md").read_text()
    assert "# Run rig" in text and "Converged window: from t = 1 s" in text and "[1, 1.499] s" in text
    assert "fig8_state_estimate.png" in text
    saved = json.loads((report / "metrics.json").read_text())["run"]
    assert saved["converged"]["f_error_rms"] == pytest.approx(got["converged"]["f_error_rms"], rel=1e-12)
    measured = tmp_path / "measured_report"
    fjr("analyze", run_bag(tmp_path / "measured", steps=400), "--report", measured)
    assert not (measured / "fig8_state_estimate.png").exists()
    assert "no figure 8" in (measured / "report.md").read_text()


def test_a_start_transient_does_not_flatten_the_converged_window():
    """f_hat of 1e13 at t = 0, then f of 1e6: the start on a symmetric-log axis, the window on its own scale."""
    import matplotlib.pyplot as plt

    from fjr_control.analysis.plots import _start_and_converged

    t = np.linspace(0.0, 4.0, 4001)
    f = 1e6 * np.sin(5.0 * t)
    f_hat = f + 1e13 * np.exp(-t / 1e-3) + 1e4 * np.sin(200.0 * t)
    fig = _start_and_converged(
        [(t, f, "--", "f"), (t, f_hat, "-", "f_hat")], converged_from=1.0, ylabel="f", title="f", limit=None
    )
    start, converged = fig.axes
    assert start.get_yscale() == "symlog" and start.get_ylim()[1] >= 1e13
    low, high = converged.get_ylim()
    assert converged.get_yscale() == "linear" and -1.2e6 < low < -0.9e6 and 0.9e6 < high < 1.2e6
    plt.close(fig)


def test_command_figure_reads_the_limit_from_the_clipped_steps(tmp_path):
    from fjr_control.analysis.metrics import Series
    from fjr_control.analysis.plots import write_command

    t = np.linspace(0.0, 2.0, 2001)
    u_raw = 3.0 * np.sin(4.0 * t)
    u = np.clip(u_raw, -2.0, 2.0)
    s = Series(t, t, t, None, None, None, None, None, None, None, u, u_raw, (np.abs(u_raw) > 2.0).astype(float))
    path = write_command(s, tmp_path / "fig7.png", label="rig")
    assert path is not None and path.stat().st_size > 10_000
    import matplotlib.image

    assert matplotlib.image.imread(path).std() > 0.05


def test_a_resent_states_answers_count_once_in_the_effort_figures():
    from pathlib import Path

    from fjr_control.analysis.bagdata import RunData
    from fjr_control.analysis.metrics import compute_metrics

    stamps = np.arange(0, 10_000_000, 1_000_000, dtype=np.int64)  # 10 states, 1 ms apart
    effort = np.linspace(-1.0, 1.0, 10)
    # Lockstep resends the first state until the controller answers: its answers repeat its stamp.
    resent = np.concatenate([[0, 0, 0], stamps[1:]])
    answers = np.concatenate([[effort[0]] * 3, effort[1:]])
    counted = compute_metrics(RunData(Path("x"), command_stamp_ns=resent, command_effort=answers))
    once = compute_metrics(RunData(Path("x"), command_stamp_ns=stamps, command_effort=effort))
    assert counted["rms_effort"] == once["rms_effort"] == pytest.approx(math.sqrt(np.mean(effort**2)), rel=1e-15)
    assert counted["rms_effort"] != pytest.approx(math.sqrt(np.mean(answers**2)), rel=1e-6)  # the old count
