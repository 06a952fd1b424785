"""``fjr demo`` end to end (shortened), checked on its output folder.

The default demo, 1.2 s (the report's converged window starts at 1 s: its figures are over 2000
steps): both runs by the offline loop, and the first 0.1 s of the adaptive one over DDS
through the three node processes, compared with it (the DDS check); and a short ``--dds`` demo,
both runs over DDS: 0.1 s each, as its assertions are on the pipeline (the bags, their counts
against the sim's own, their metadata, the report), not on the run's figures.
"""

import json
import subprocess

import pytest
import yaml
from harness.launch import executable_path, private_domain
from PIL import Image

pytestmark = pytest.mark.slow  # the whole demo: several node processes, bags, figures


def test_demo_writes_bags_figures_metrics_and_report(ros_domain, tmp_path):
    output = tmp_path / "demo"
    with private_domain() as second_domain:
        _run_and_check(output, ros_domain, second_domain)


def _run_and_check(output, *domains):
    run = subprocess.run(
        [str(executable_path("fjr")), "demo", "--duration", "1.2", "--dds-check", "0.1", "--output", str(output),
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
    # One message of each topic for every step (the offline loop resends nothing).
    for mode in ("asmc", "pi"):
        counts = metrics[mode]["whole"]["message_counts"]
        assert counts == {topic: 12001 for topic in counts} and len(counts) == 4, counts
    report = (output / "report.md").read_text()
    assert "Figure 3" in report and "Figure 6" in report and "converged window is the run after its first 1 s" in report
    assert report.count("12001 controller records for 12001 states published") == 2, report[-600:]
    # The DDS check ran the adaptive run through the nodes and found every recorded field equal.
    check = "DDS check: 1001 steps over DDS equal the offline loop to 1e-9 (asmc 1001)"
    assert check in run.stdout and check in report, run.stdout[-2000:]
    assert _custom_data(output / "dds-check" / "bags" / "asmc") == JOINTS == _custom_data(output / "bags" / "asmc")
    assert len(list((output / "dds-check" / "logs").glob("fjr_controller-*.log"))) == 1
    assert "warning" not in run.stdout
    assert (output / "bags" / "asmc" / "metadata.yaml").is_file() and (
        output / "bags" / "pi" / "metadata.yaml"
    ).is_file()


def test_demo_dds_runs_the_whole_experiment_over_dds(ros_domain, tmp_path):
    output = tmp_path / "demo-dds"
    with private_domain() as second_domain:
        run = subprocess.run(
            [str(executable_path("fjr")), "demo", "--dds", "--duration", "0.1", "--output", str(output),
             "--domain-id", str(ros_domain), str(second_domain)],
            capture_output=True, text=True, timeout=600, check=False,
        )  # fmt: skip
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    report = (output / "report.md").read_text()
    assert report.startswith("# fjr demo") and "Lockstep over DDS" in report and "DDS check" not in report
    # Each bag checked against the sim's own count of the states it published (its last log line).
    assert report.count("1001 controller records for 1001 states published") == 2, report[-600:]
    assert not (output / "dds-check").exists() and "warning" not in run.stdout
    # The recorder stores the joint names, as the offline bags do.
    for mode in ("asmc", "pi"):
        assert _custom_data(output / "bags" / mode) == JOINTS


JOINTS = {"link_joint_name": "link_joint", "motor_joint_name": "motor_joint"}


def _custom_data(bag):
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
