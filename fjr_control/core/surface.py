"""Sliding surfaces, eqs. (9)-(11) of the report.

Tracking error e = z1 - yd with derivatives e' = z2 - yd', e'' = z3 - yd'',
e''' = z4 - yd'''. Each surface returns s and ebar, where s' = e'''' + ebar,
so that with z4' = f + m u:  s' = f + m u - yd'''' + ebar   (11).
"""

from __future__ import annotations

from typing import Any

from fjr_control.core.plant import Vector
from fjr_control.core.validation import choice

SURFACES = ("proportional", "integral")


def proportional_terms(e: Any, lambda_: Any) -> tuple[Any, Any]:
    """(s, ebar) of eq. (9) on plain numbers: e as four floats, or four (N,) rows of a batch."""
    e0, e1, e2, e3 = e[0], e[1], e[2], e[3]
    lam = lambda_
    s = e3 + 3.0 * lam * e2 + 3.0 * lam**2 * e1 + lam**3 * e0
    ebar = 3.0 * lam * e3 + 3.0 * lam**2 * e2 + lam**3 * e1
    return s, ebar


def integral_term(lambda_: Any, integral_e: Any) -> Any:
    r"""The integral's part of the integral surface, the learnt quantity core/safety.py bounds.

    .. math:: \lambda^4 \int e \, dt

    On floats or on (N,) rows of a batch.
    """
    return lambda_**4 * integral_e


def integral_terms(e: Any, integral_e: Any, lambda_: Any) -> tuple[Any, Any]:
    """(s, ebar) of the integral surface on plain numbers (floats or (N,) rows), as ``integral_surface``."""
    e0, e1, e2, e3 = e[0], e[1], e[2], e[3]
    lam = lambda_
    s = e3 + 4.0 * lam * e2 + 6.0 * lam**2 * e1 + 4.0 * lam**3 * e0 + integral_term(lam, integral_e)
    ebar = 4.0 * lam * e3 + 6.0 * lam**2 * e2 + 4.0 * lam**3 * e1 + lam**4 * e0
    return s, ebar


def proportional_surface(e: Vector, lambda_: float) -> tuple[float, float]:
    """Eq. (9): s = (d/dt + lambda)^3 e = e''' + 3 l e'' + 3 l^2 e' + l^3 e.

    Returns (s, ebar) with ebar = 3 l e''' + 3 l^2 e'' + l^3 e'.
    """
    s, ebar = proportional_terms(e, lambda_)
    return float(s), float(ebar)


def integral_surface(e: Vector, integral_e: float, lambda_: float) -> tuple[float, float]:
    """The surface whose ebar the report prints: s = (d/dt + lambda)^4 of the integral of e.

    s = e''' + 4 l e'' + 6 l^2 e' + 4 l^3 e + l^4 int(e);
    ebar = 4 l e''' + 6 l^2 e'' + 4 l^3 e' + l^4 e (doc/control-law.md, sections 5 and 10).
    """
    s, ebar = integral_terms(e, integral_e, lambda_)
    return float(s), float(ebar)


def sliding_surface(kind: str, e: Vector, integral_e: float, lambda_: float) -> tuple[float, float]:
    """Dispatch on ``kind`` ("proportional" = eq. (9), "integral")."""
    if choice("surface", kind, SURFACES) == "proportional":
        return proportional_surface(e, lambda_)
    return integral_surface(e, integral_e, lambda_)
