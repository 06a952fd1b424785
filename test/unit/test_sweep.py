"""``fjr sweep``: one closed-loop run per cell, a CSV row each, a PNG, divergence flagged."""

import csv
from pathlib import Path

from fjr_control.cli import main

RIG = Path(__file__).resolve().parents[2] / "config" / "rig_1khz.yaml"


def test_sweep_writes_a_row_per_cell_and_flags_the_unstable_one(tmp_path, capsys):
    out_csv, out_png = tmp_path / "grid.csv", tmp_path / "grid.png"
    # eta T = 3 at 1 ms is past the eta T = 2 limit of the sampled reaching law.
    code = main(
        [
            "sweep",
            str(RIG),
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
