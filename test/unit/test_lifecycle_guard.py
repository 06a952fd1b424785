"""The transition guard of fjr_control/lifecycle.py: an exception in a transition callback is logged
with its traceback (rclpy would turn it into ERROR silently) and the callback returns ERROR."""

from __future__ import annotations

from fjr_control.ros.lifecycle import ERROR, SUCCESS, transition


class Log:
    def __init__(self):
        self.errors = []

    def error(self, text, **_):
        self.errors.append(text)


class Node:
    def __init__(self):
        self.log = Log()

    def get_logger(self):
        return self.log

    @transition
    def on_configure(self, state):
        return self._build()

    def _build(self):
        raise ZeroDivisionError("a bug in configure")

    @transition
    def on_activate(self, state):
        return SUCCESS


def test_an_exception_in_a_transition_is_logged_with_its_traceback_and_gives_error():
    node = Node()
    assert node.on_configure(None) is ERROR
    assert len(node.log.errors) == 1
    line = node.log.errors[0]
    assert "\n" not in line
    assert "on_configure raised: ZeroDivisionError: a bug in configure" in line
    assert "_build" in line and "test_lifecycle_guard.py" in line  # the frames, innermost first


def test_a_transition_that_returns_is_passed_through():
    node = Node()
    assert node.on_activate(None) is SUCCESS
    assert node.log.errors == []
