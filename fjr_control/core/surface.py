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


def surface_coefficients(kind: str, lambda_: Any) -> tuple[Any, ...]:
    r"""The binomial coefficients of the surface ``kind`` for ``surface_terms``: once per lambda.

    .. math::

        (d/dt + \lambda)^3 e:\ (3 \lambda,\ 3 \lambda^2,\ \lambda^3),\qquad
        (d/dt + \lambda)^4 \textstyle\int e:\ (4 \lambda,\ 6 \lambda^2,\ 4 \lambda^3,\ \lambda^4)

    for "proportional" and "integral". Floats, or (N,) rows of a batch's lambdas.
    """
    lam = lambda_
    if kind == "proportional":
        return (3.0 * lam, 3.0 * lam**2, lam**3)
    return (4.0 * lam, 6.0 * lam**2, 4.0 * lam**3, lam**4)


def surface_terms(e: Any, integral_e: Any, coefficients: tuple[Any, ...]) -> tuple[Any, Any]:
    r"""(s, ebar) of a surface from its ``surface_coefficients`` c, on plain numbers.

    .. math::

        s = e^{(3)} + c_0 e^{(2)} + c_1 e^{(1)} + c_2 e\ [+\, c_3 \textstyle\int e],\qquad
        \bar e = c_0 e^{(3)} + c_1 e^{(2)} + c_2 e^{(1)}\ [+\, c_3 e]

    the bracketed terms for the integral surface's four coefficients (``integral_e`` is unused
    with three). e as four floats, or four (N,) rows of a batch.
    """
    e0, e1, e2, e3 = e[0], e[1], e[2], e[3]
    if len(coefficients) == 3:
        c0, c1, c2 = coefficients
        return e3 + c0 * e2 + c1 * e1 + c2 * e0, c0 * e3 + c1 * e2 + c2 * e1
    c0, c1, c2, c3 = coefficients
    return e3 + c0 * e2 + c1 * e1 + c2 * e0 + c3 * integral_e, c0 * e3 + c1 * e2 + c2 * e1 + c3 * e0


def proportional_terms(e: Any, lambda_: Any) -> tuple[Any, Any]:
    """(s, ebar) of eq. (9) on plain numbers: e as four floats, or four (N,) rows of a batch."""
    return surface_terms(e, 0.0, surface_coefficients("proportional", lambda_))


def integral_term(lambda_: Any, integral_e: Any) -> Any:
    r"""The integral's part of the integral surface, the learnt quantity core/safety.py bounds.

    .. math:: \lambda^4 \int e \, dt

    On floats or on (N,) rows of a batch.
    """
    return lambda_**4 * integral_e


def integral_terms(e: Any, integral_e: Any, lambda_: Any) -> tuple[Any, Any]:
    """(s, ebar) of the integral surface on plain numbers (floats or (N,) rows), as ``integral_surface``."""
    return surface_terms(e, integral_e, surface_coefficients("integral", lambda_))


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
