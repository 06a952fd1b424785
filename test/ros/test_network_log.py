"""A started node says at once who may publish to it: the domain and discovery range it really runs with."""

from harness.launch import PREFIX, wait_for

from fjr_control.ros.runtime import NETWORK_LOG

PAPER = str(PREFIX / "share" / "fjr_control" / "config" / "paper.yaml")


def start_line(output):
    """The ``key=value`` fields of the node's start line, or None before it is written."""
    for line in output.splitlines():
        if NETWORK_LOG in line:
            head = line.split(NETWORK_LOG, 1)[1].split("(", 1)[0]
            return dict(item.split("=", 1) for item in head.split())
    return None


def test_the_controller_logs_its_domain_id_and_discovery_range_at_start(launcher):
    controller = launcher.start("fjr_controller", "--ros-args", "--params-file", PAPER)
    fields = wait_for(lambda: start_line(controller.output), timeout=60.0, what="the controller's network line")
    assert fields["ROS_DOMAIN_ID"] == str(launcher.domain)  # the test's private domain, as the context took it
    assert fields["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert fields["ROS_SECURITY_ENABLE"] == "false"
    assert controller.running()


def test_the_recorder_logs_the_discovery_range_of_its_environment(launcher, tmp_path):
    # OFF: discovery of no other process, so this test reaches no network; the line must say OFF, not LOCALHOST.
    recorder = launcher.start(
        "fjr_recorder", "--ros-args", "-p", f"output:={tmp_path / 'bag'}", ROS_AUTOMATIC_DISCOVERY_RANGE="OFF"
    )
    fields = wait_for(lambda: start_line(recorder.output), timeout=60.0, what="the recorder's network line")
    assert fields["ROS_DOMAIN_ID"] == str(launcher.domain)
    assert fields["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "OFF"
