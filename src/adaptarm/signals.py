"""Signals every layer passes around: the desired trajectory at one instant."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Reference(NamedTuple):
    """Desired trajectory at one instant: q_d, q_d', q_d''."""

    q_d: np.ndarray
    qd_d: np.ndarray
    qdd_d: np.ndarray


__all__ = ["Reference"]
