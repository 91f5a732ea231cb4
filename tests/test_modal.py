"""The analytical modal model (paper §2–4) against closed forms and the paper's Table 1."""

import math

import numpy as np
import pytest

from shoerig.sim.modal import TABLE1, ModalSystem, simulate_modal


def frýba_midspan(P, rhoA, EI, L, v, t, modes=60):
    """Closed-form series: undamped simply supported beam under a moving constant force (Frýba)."""
    u = np.zeros_like(t)
    for j in range(1, modes + 1):
        wj = (j * math.pi / L) ** 2 * math.sqrt(EI / rhoA)
        Om = j * math.pi * v / L
        u += (2 * P / (rhoA * L)) / (wj**2 - Om**2) * (np.sin(Om * t) - Om / wj * np.sin(wj * t)) \
            * math.sin(j * math.pi / 2)
    return u


@pytest.mark.parametrize("v", [4.8, 24.0, 48.0])
def test_moving_constant_force_matches_fryba(v):
    # a massless, springless shoe: the preload is a moving constant force
    sys_ = ModalSystem(14.5, 7.67e5, 4.8, shoe_mass=1e-9, shoe_stiffness=0.0, shoe_damping=0.0, preload=130.0)
    r = simulate_modal(sys_, v, modes=9, steps=4000)
    exact = frýba_midspan(130.0, 14.5, 7.67e5, 4.8, v, r.t)
    # 9 modes against 60 (the truncation is far below), Newmark period error at 4000 steps
    assert np.max(np.abs(r.deflection(2.4) - exact)) < 0.005 * np.max(np.abs(exact))


def test_slow_pass_is_quasi_static():
    r = simulate_modal(TABLE1, 0.5, modes=3, steps=2000)
    static = 130.0 * 4.8**3 / (48 * 7.67e5)  # P L³ / 48 EI = 0.39 mm (REFERENCE_VALUES)
    # three modes hold 98.6 % of the static midspan deflection (Σ 1/i⁴ over odd i ≤ 3 / π⁴/96)
    assert np.max(r.deflection(2.4)) == pytest.approx(static * (1 + 1 / 81) / (math.pi**4 / 96), rel=0.01)


def test_table1_reproduced_and_the_papers_5_6_mm_is_not():
    stds = {}
    for v in (4.8, 24.0, 48.0):
        r = simulate_modal(TABLE1, v)
        stds[v] = r.contact_force.std()
        peak = np.max(np.abs(r.deflection(2.4)))
        assert peak < 1e-3  # Table 1 as printed cannot deflect the span 5.6 mm: 0.58 mm at 48 m/s
    assert stds[4.8] == pytest.approx(0.29, rel=0.15)  # paper: 0.29 N at 4.8 m/s (measured 0.26)
    assert stds[48.0] > stds[24.0] > stds[4.8]          # paper: rises to 2.5 N at 48 m/s (here 4.1)
