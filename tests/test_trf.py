"""The compiled record fits (shoerig.identify.trf) against SciPy's least_squares, their reference.

The compiled solver is SciPy's method 'trf' line for line; it must reach SciPy's solution on every
kind of record the fits meet: smooth laws (viscous, quadratic, cubic), dry friction (a residual
with kinks where the plate stops), a held break-away force and the stop.
"""

import math

import numpy as np
import pytest

import shoerig.identify.fitting as F
from shoerig.identify.trf import EFFECT_CODE, record_residual
from shoerig.shoegear import Shoegear, free_response

K, F0, M = 230.0, 125.0, 0.83
T = np.arange(0.0, 3.0, 1 / 200.0)
NOISE = 2e-6  # m: the paper camera's frame noise

CASES = [
    (("viscous_damping",), dict(viscous_damping=0.9), 134.0),
    (("viscous_damping", "quadratic_damping"), dict(viscous_damping=0.6, quadratic_damping=30.0), 134.0),
    (("viscous_damping", "cubic_stiffness"), dict(viscous_damping=0.6, cubic_stiffness=5000.0), 134.0),
    (("coulomb_friction",), dict(coulomb_friction=0.4), 134.0),
    (("viscous_damping", "coulomb_friction", "end_stop"), dict(viscous_damping=0.5, coulomb_friction=0.2,
                                                             restitution=0.4), 118.0),
    (("coulomb_friction", "stiction", "cubic_stiffness"), dict(coulomb_friction=0.5, stiction_force=1.5,
                                                               cubic_stiffness=3000.0), 134.0),
]


def _record(effects, kw, load_after, seed):
    shoe = Shoegear(equivalent_mass=M, stiffness=K, threshold_force=F0, **kw)
    d = free_response(shoe, load_after, 0.3, 0.09, T) + np.random.default_rng(seed).normal(0, NOISE, T.size)
    w = math.sqrt(K / M)
    init = {"w": 1.01 * w, "w_measured": w, "tc": 0.301}
    for e in effects:
        p = F.EFFECT_PARAMETER[e]
        v = kw.get(p.name, 0.1) if e != "stiction" else kw["stiction_force"] - kw["coulomb_friction"]
        init[e] = 0.7 * v
    return d, init, load_after, shoe


def _fit(monkeypatch, compiled, effects, d, init, load_after, fixed=None):
    monkeypatch.setattr(F, "COMPILED_FITS", compiled)
    calls = []
    solver = F.trf_record
    monkeypatch.setattr(F, "trf_record", lambda *a, **kw: calls.append(1) or solver(*a, **kw))
    res = F.fit_candidate(effects, T, d, {"k": K, "F0": F0}, init, load_after, 0.09, NOISE, fixed=fixed)
    assert bool(calls) == compiled   # (the path under test was the one taken)
    return res


@pytest.mark.parametrize("effects,kw,load_after", CASES, ids=["+".join(c[0]) for c in CASES])
def test_compiled_fit_reaches_scipys_solution(monkeypatch, effects, kw, load_after):
    d, init, load_after, _ = _record(effects, kw, load_after, seed=3)
    ref = _fit(monkeypatch, False, effects, d, init, load_after)
    new = _fit(monkeypatch, True, effects, d, init, load_after)
    # the same algorithm; only rounding differs (BLAS/LAPACK call order), which the trust-region
    # path carries to the solution at the solver's xtol (1e-9) times the problem's conditioning:
    # 1e-6 of each parameter is far below its standard error (1e-3 to 1e-2 of it here)
    assert new.rms == pytest.approx(ref.rms, rel=1e-6)
    for name, v in ref.params.items():
        assert new.params[name] == pytest.approx(v, rel=1e-6, abs=1e-9 * max(1.0, abs(v))), name
    assert new.shoe.equivalent_mass == pytest.approx(ref.shoe.equivalent_mass, rel=1e-6)
    assert new.t_change == pytest.approx(ref.t_change, abs=1e-9)


def test_compiled_fit_with_a_held_breakaway_force(monkeypatch):
    effects, kw, load_after = CASES[-1]
    d, init, load_after, shoe = _record(effects, kw, load_after, seed=4)
    fixed = {"stiction_force": 1.4}
    ref = _fit(monkeypatch, False, effects, d, init, load_after, fixed)
    new = _fit(monkeypatch, True, effects, d, init, load_after, fixed)
    assert new.rms == pytest.approx(ref.rms, rel=1e-6)  # reason: as above
    assert new.shoe.breakaway_force == pytest.approx(ref.shoe.breakaway_force, rel=1e-9)


@pytest.mark.parametrize("effects,kw,load_after", CASES, ids=["+".join(c[0]) for c in CASES])
def test_compiled_residual_is_the_models(effects, kw, load_after):
    d, init, load_after, shoe = _record(effects, kw, load_after, seed=5)
    x0, lo, hi = F._bounds(effects, dict(init, dF=0.3), {"k": K, "F0": F0})
    py, tc = F._unpack(x0, effects, {"k": K, "F0": F0})
    expected = F._simulate_record(py, tc, 0.09, load_after, T) - d
    codes = np.array([EFFECT_CODE[e] for e in effects])
    got = record_residual(x0, codes, K, F0, 0.0, -1.0, 0.09, load_after, T, d, float(F.STEPS_PER_PERIOD))
    # the same compiled kernel on the same parameters: equal but for the mass k/ω² (one rounding)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
