"""The start line of every node: who may publish to it (domain, discovery range, static peers, DDS security)."""

from fjr_control.ros.runtime import NETWORK_LOG, discovery_range, network_exposure


def fields(line):
    """The ``key=value`` fields of the start line, up to the words in brackets."""
    assert line.startswith(NETWORK_LOG + " ")
    head = line[len(NETWORK_LOG) :].split("(", 1)[0]
    return dict(item.split("=", 1) for item in head.split())


def test_the_discovery_range_is_the_one_rcl_takes():
    assert discovery_range({}) == "SUBNET"  # rcl's default: every machine reachable by multicast
    assert discovery_range({"ROS_AUTOMATIC_DISCOVERY_RANGE": "localhost"}) == "LOCALHOST"
    assert discovery_range({"ROS_AUTOMATIC_DISCOVERY_RANGE": ""}) == "SUBNET"
    assert discovery_range({"ROS_LOCALHOST_ONLY": "1"}) == "LOCALHOST"  # the deprecated switch, still honoured
    assert discovery_range({"ROS_LOCALHOST_ONLY": "1", "ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}) == "OFF"


def test_a_default_environment_is_named_open_to_the_subnet_without_authentication():
    line = network_exposure(0, {})
    assert fields(line) == {
        "ROS_DOMAIN_ID": "0",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "ROS_STATIC_PEERS": "-",
        "ROS_SECURITY_ENABLE": "false",
        "ROS_SECURITY_STRATEGY": "-",
    }
    assert "subnet" in line and "no authentication" in line and "\n" not in line


def test_a_rig_pc_on_localhost_with_enforced_security_and_peers_is_named_so():
    env = {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_STATIC_PEERS": "192.168.7.2; rig-pc",
        "ROS_SECURITY_ENABLE": "true",
        "ROS_SECURITY_STRATEGY": "Enforce",
    }
    line = network_exposure(42, env)
    assert fields(line) == {
        "ROS_DOMAIN_ID": "42",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_STATIC_PEERS": "192.168.7.2;rig-pc",
        "ROS_SECURITY_ENABLE": "true",
        "ROS_SECURITY_STRATEGY": "Enforce",
    }
    assert "static peers" in line and "authenticated" in line


def test_security_enabled_without_a_strategy_is_permissive_as_in_rcl():
    line = network_exposure(7, {"ROS_SECURITY_ENABLE": "true"})
    assert fields(line)["ROS_SECURITY_STRATEGY"] == "Permissive"
    assert "unsecured" in line
