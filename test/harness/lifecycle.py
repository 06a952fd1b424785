"""The controller's lifecycle services as `ros2 lifecycle` calls them (lifecycle_msgs ChangeState, GetState)."""

from __future__ import annotations

from typing import Any


def change_state(probe: Any, label: str, node: str = "fjr_controller") -> bool:
    """Request the transition ``label`` (configure, activate, deactivate, cleanup, shutdown); its success."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    request = ChangeState.Request(transition=Transition(label=label))
    return bool(probe.call(ChangeState, f"/{node}/change_state", request).success)


def get_state(probe: Any, node: str = "fjr_controller") -> str:
    """The node's lifecycle state label."""
    from lifecycle_msgs.srv import GetState

    return str(probe.call(GetState, f"/{node}/get_state", GetState.Request()).current_state.label)
