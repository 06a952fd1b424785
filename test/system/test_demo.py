"""``fjr demo`` end to end over DDS (shortened), checked on its output folder."""

import json
import subprocess

import pytest
from harness.launch import executable_path, private_domain
from PIL import Image

pytestmark = pytest.mark.slow  # the whole demo: several node processes, bags, figures


def test_demo_writes_bags_figures_metrics_and_report(ros_domain, tmp_path):
    output = tmp_path / "demo"
    with private_domain() as second_domain:
        _run_and_check(output, ros_domain, second_domain)


def _run_and_check(output, *domains):
    run = subprocess.run(
        [str(executable_path("fjr")), "demo", "--duration", "1.5", "--output", str(output),
         "--domain-id", *map(str, domains)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "asmc" in run.stdout and "pi" in run.stdout and str(output) in run.stdout
    figures = ("fig3_tracking.png", "fig4_f_estimate.png", "fig5_m_estimate.png", "fig6_error_compare.png")
    for name in (*figures, "fig7_command.png", "fig7_command_pi.png"):
        with Image.open(output / name) as image:
            image.verify()
            assert image.format == "PNG" and image.size[0] > 300 and image.size[1] > 200
    metrics = json.loads((output / "metrics.json").read_text())
    assert metrics["asmc"]["converged"]["rms_error"] < 1e-3
    assert metrics["pi"]["converged"]["rms_error"] > 1.0
    # What figure 4's lower panel shows: over the converged window f_hat follows f, to well within f's own size
    # (the whole run's figure is ruled by the first millisecond's f_hat of about 1e13 rad/s^4).
    converged, whole = metrics["asmc"]["converged"], metrics["asmc"]["whole"]
    assert converged["f_error_rms"] < 0.2 * converged["f_rms"], converged
    assert whole["f_error_max"] > 1e3 * converged["f_error_max"], (whole["f_error_max"], converged)
    assert metrics["asmc"]["whole"]["clipped_share"] == 0.0  # the report's loop has no torque limit (fig7)
    # Nothing lost: one command recorded for every recorded state (the last command is the zero on shutdown).
    for mode in ("asmc", "pi"):
        counts = metrics[mode]["whole"]["message_counts"]
        assert counts["joint_states"] >= 15001 and counts["fjr_controller/state"] >= 15001, counts
    report = (output / "report.md").read_text()
    assert "Figure 3" in report and "Figure 6" in report and "converged window is the run after its first 1 s" in report
    # The demo checks each bag against the sim's own count of the states it published (its last log line).
    assert report.count("15001 controller records for 15001 states published") == 2, report[-600:]
    assert "warning" not in run.stdout
    assert (output / "bags" / "asmc" / "metadata.yaml").is_file() and (
        output / "bags" / "pi" / "metadata.yaml"
    ).is_file()
