"""``fjr sweep``: one closed-loop run per cell, a CSV row each, a PNG, divergence flagged."""

import csv
from pathlib import Path

import pytest

from fjr_control.cli import main

RIG = Path(__file__).resolve().parents[2] / "config" / "rig_1khz.yaml"
# The hand-tuned rig controller, on the rig's differenced velocities: there eta T = 3 loses the link within
# 1.5 s; with the shipped file's state estimator it does not within that time.
HANDTUNED = Path(__file__).resolve().parents[1] / "fixtures" / "handtuned" / "rig_1khz.yaml"


@pytest.mark.slow
def test_sweep_writes_a_row_per_cell_and_flags_the_unstable_one(tmp_path, capsys):
    out_csv, out_png = tmp_path / "grid.csv", tmp_path / "grid.png"
    # eta T = 3 at 1 ms is past the eta T = 2 limit of the sampled reaching law.
    code = main(
        [
            "sweep",
            str(HANDTUNED),
            "--periods",
            "1e-3",
            "--lambda",
            "100",
            "--eta",
            "30",
            "3000",
            "--gamma",
            "1000",
            "--duration",
            "1.5",
            "--window",
            "0.5",
            "--csv",
            str(out_csv),
            "--png",
            str(out_png),
        ]
    )
    assert code == 0
    rows = list(csv.DictReader(out_csv.open()))
    assert [(float(r["period"]), float(r["lambda"]), float(r["eta"]), float(r["gamma_f"])) for r in rows] == [
        (1e-3, 100.0, 30.0, 1000.0),
        (1e-3, 100.0, 3000.0, 1000.0),
    ]
    stable, unstable = rows
    assert stable["diverged"] == "False" and float(stable["rms_error"]) < 0.05
    assert unstable["diverged"] == "True"
    assert out_png.stat().st_size > 1000 and out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "2 runs" in capsys.readouterr().out


def test_sweep_refuses_a_bad_window(tmp_path, capsys):
    code = main(["sweep", str(RIG), "--duration", "1", "--window", "2", "--csv", str(tmp_path / "a.csv")])
    assert code == 2
    assert "window" in capsys.readouterr().err


@pytest.mark.slow
def test_a_sweep_on_a_dask_cluster_writes_the_same_file(tmp_path):
    # A real LocalCluster, two workers (threads in this process: process workers would import the
    # package twice more and take seconds); the cells go to it as batches, a period per batch.
    from distributed import LocalCluster

    grid = ["--periods", "1e-3", "5e-4", "--lambda", "80", "120", "--eta", "50", "--gamma", "500", "1000"]
    common = [str(RIG), *grid, "--duration", "0.6", "--window", "0.2"]
    local = tmp_path / "local.csv"
    assert main(["sweep", *common, "--csv", str(local), "--png", str(tmp_path / "local.png")]) == 0
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        remote = tmp_path / "remote.csv"
        code = main(
            [
                "sweep",
                *common,
                "--scheduler",
                cluster.scheduler_address,
                "--csv",
                str(remote),
                "--png",
                str(tmp_path / "r.png"),
            ]
        )
        assert code == 0
        # The batches ran as tasks of that scheduler (one per period), not in this call.
        assert "run_chunk" in cluster.scheduler.task_prefixes
    assert remote.read_bytes() == local.read_bytes()
    rows = list(csv.DictReader(local.open()))
    assert len(rows) == 8 and set(rows[0]) == {
        "period",
        "lambda",
        "eta",
        "gamma_f",
        "rms_error",
        "max_abs_error",
        "peak_effort",
        "u_total_variation_rate",
        "clipped_share",
        "diverged",
    }
    assert all(float(r["u_total_variation_rate"]) > 0.0 and 0.0 <= float(r["clipped_share"]) <= 1.0 for r in rows)
