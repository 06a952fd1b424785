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
    for name in ("fig3_tracking.png", "fig4_f_estimate.png", "fig5_m_estimate.png", "fig6_error_compare.png"):
        with Image.open(output / name) as image:
            image.verify()
            assert image.format == "PNG" and image.size[0] > 300 and image.size[1] > 200
    metrics = json.loads((output / "metrics.json").read_text())
    assert metrics["asmc"]["converged"]["rms_error"] < 1e-3
    assert metrics["pi"]["converged"]["rms_error"] > 1.0
    # Nothing lost: one command recorded for every recorded state (the last command is the zero on shutdown).
    for mode in ("asmc", "pi"):
        counts = metrics[mode]["whole"]["message_counts"]
        assert counts["joint_states"] >= 15001 and counts["fjr_controller/state"] >= 15001, counts
    report = (output / "report.md").read_text()
    assert "Figure 3" in report and "Figure 6" in report
    assert (output / "bags" / "asmc" / "metadata.yaml").is_file() and (
        output / "bags" / "pi" / "metadata.yaml"
    ).is_file()
