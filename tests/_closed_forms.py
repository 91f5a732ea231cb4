"""Closed-form references shared by the simulator tests."""

import math

import numpy as np


def fryba(P, rhoA, EI, L, v, t, x, modes=80):
    """Undamped simply supported beam under a constant force P moving at v (Frýba 1972, series).

    Deflection [m] at x [m] and times t [s] (force at vt, entering at t = 0).
    """
    u = np.zeros_like(np.asarray(t, float))
    for j in range(1, modes + 1):
        wj = (j * math.pi / L) ** 2 * math.sqrt(EI / rhoA)
        om = j * math.pi * v / L
        u = u + (2 * P / (rhoA * L)) / (wj**2 - om**2) * (np.sin(om * t) - om / wj * np.sin(wj * t)) \
            * math.sin(j * math.pi * x / L)
    return u
