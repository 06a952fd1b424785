"""The demo's errors (no rclpy: the DDS check and its tests import them without a ROS graph)."""

from fjr_control.core.errors import FjrError


class DemoError(FjrError):
    """A demo run could not be completed."""


class DdsCheckError(DemoError):
    """The short run over DDS differs from the offline loop that wrote the demo's bags."""
