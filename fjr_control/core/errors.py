"""Domain exceptions of the numerical core.

Every error the core raises on bad input is a :class:`FjrError`, so callers
(nodes, the command line) can turn it into one line without a traceback.
"""

from __future__ import annotations


class FjrError(Exception):
    """Base class of every error raised by fjr_control."""


class InvalidArgumentError(FjrError, ValueError):
    """An argument is non-finite, of the wrong shape or out of its range."""


class ScenarioError(FjrError):
    """A scenario or parameter file cannot be used."""


class DivergenceError(FjrError, ArithmeticError):
    """A closed-loop run left the finite numbers."""


class ImplausibleStateError(InvalidArgumentError):
    """A measured state is finite but outside the rig's physical envelope (core/safety.py)."""


class EstimateBoundError(FjrError, ArithmeticError):
    """A step would leave the estimates or the integral beyond their bound; the controller restarted."""


class EstimatesFileError(FjrError):
    """A learnt-state file (core/warmstart.py) cannot be read, is corrupt, or belongs to another setup."""
