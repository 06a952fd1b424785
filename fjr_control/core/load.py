r"""A simulated rig's varying load: the link mass M of eq. (5) over time (I is held).

.. math::

    \frac{M(t)}{M} = s(t)\,\big(1 + a \sin(\omega t)\big), \qquad
    s(t) = \begin{cases} s_f & t \ge t_s \\ 1 & t < t_s \end{cases}

(``load_step_factor`` s_f, ``load_step_time`` t_s, ``load_periodic_amplitude`` a,
``load_periodic_frequency`` omega), held over each period. One rule for the
simulated rig (floats) and the batched rigs ((N,) arrays, one entry per rig).
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

Num = TypeVar("Num", float, NDArray[np.float64])


def mass_factor(t: float, *, step_time: Num, step_factor: Num, periodic_amplitude: Num, periodic_frequency: Num) -> Num:
    """M(t) / M at rig time t (s): the module's equation; floats for one rig, (N,) arrays for a batch.

    A factor of 1 (no step, no periodic part) is exactly 1, so a rig without a load keeps its M.
    """
    if isinstance(step_factor, np.ndarray):
        stepped = np.where((step_factor != 1.0) & (t >= step_time), step_factor, 1.0)
        factor: Num = stepped * (1.0 + periodic_amplitude * np.sin(periodic_frequency * t))
        return factor
    scalar = step_factor if step_factor != 1.0 and t >= step_time else 1.0
    if periodic_amplitude > 0.0:
        scalar *= 1.0 + periodic_amplitude * math.sin(periodic_frequency * t)
    return scalar
