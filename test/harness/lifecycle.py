"""The controller's lifecycle services as `ros2 lifecycle` calls them (lifecycle_msgs ChangeState, GetState)."""

from __future__ import annotations

from typing import Any

# The state each transition ends in when it succeeds.
GOAL_STATE = {
    "configure": "inactive",
    "activate": "active",
    "deactivate": "inactive",
    "cleanup": "unconfigured",
    "shutdown": "finalized",
}

# s for the reply to one transition request: a wall-clock budget, not a behaviour. Under load (the
# shutdown transition writes the final zero effort and the learnt state) a reply took over 5 s.
TRANSITION_TIMEOUT = 60.0


def change_state(probe: Any, label: str, node: str = "fjr_controller") -> bool:
    """Request the transition ``label`` (configure, activate, deactivate, cleanup, shutdown); its success.

    A transition is not idempotent (sent again after it happened, it is refused), so it is sent once
    and its reply awaited as long as a loaded machine needs. A reply that never comes (lost on a new
    client whose reader had not matched yet) is read from the state the node is in: the goal or not.
    """
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    request = ChangeState.Request(transition=Transition(label=label))
    try:
        reply = probe.call(ChangeState, f"/{node}/change_state", request, timeout=TRANSITION_TIMEOUT, attempts=1)
    except TimeoutError:
        return get_state(probe, node) == GOAL_STATE[label]
    return bool(reply.success)


def get_state(probe: Any, node: str = "fjr_controller") -> str:
    """The node's lifecycle state label."""
    from lifecycle_msgs.srv import GetState

    return str(probe.call(GetState, f"/{node}/get_state", GetState.Request()).current_state.label)
