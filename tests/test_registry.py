"""The parameter registry and the one force law (issue 10)."""

import math

import numpy as np
import pytest

from shoerig import shoegear as sg
from shoerig.errors import ParameterError
from shoerig.shoegear import EFFECTS, PARAMETERS, Shoegear, parameter


FULL = Shoegear(equivalent_mass=1.47, stiffness=260.6, threshold_force=120.0, cubic_stiffness=-30.0,
                viscous_damping=0.12, quadratic_damping=0.5, coulomb_friction=0.38, stiction_force=0.9,
                restitution=0.35, stop_deflection=0.002)


def test_registry_covers_every_field_and_effect():
    names = [p.name for p in PARAMETERS]
    assert names == [f for f in Shoegear.__dataclass_fields__]
    # every effect of the contract has exactly one fitted parameter
    assert sorted(sg.EFFECT_PARAMETER) == sorted(EFFECTS)
    assert parameter("stop_deflection_mm").name == "stop_deflection"
    assert parameter("viscous_damping").key == "viscous_damping_N_s_per_m"
    with pytest.raises(KeyError, match="known"):
        parameter("damping")


def test_to_from_dict_round_trip():
    d = FULL.to_dict()
    assert d["stop_deflection_mm"] == pytest.approx(2.0, rel=1e-15)  # the mm key is scaled
    assert Shoegear.from_dict(d) == FULL
    assert "stiction_force_N" not in FULL.with_(stiction_force=None).to_dict()
    # a partial dict over a base; a break-away force below Fc is raised to it
    s = Shoegear.from_dict({"coulomb_friction_N": 1.0, "stiction_force_N": 0.5, "other": 3}, base=FULL)
    assert (s.coulomb_friction, s.stiction_force, s.stiffness) == (1.0, 1.0, FULL.stiffness)
    with pytest.raises(ParameterError, match="unknown"):
        Shoegear.from_dict({"other": 3}, base=FULL, strict=True)
    with pytest.raises(ParameterError, match="missing"):
        Shoegear.from_dict({"viscous_damping_N_s_per_m": 1.0})


def test_force_law_once_and_integrators_agree():
    """Python law, compiled law, the DOP853 phase solver and the compiled RK4 agree where they overlap."""
    rng = np.random.RandomState(3)
    d, v = rng.uniform(0, 0.08, 50), rng.uniform(-1, 1, 50)
    py = sg.restoring_force(d, v, FULL)
    comp = np.array([sg.law_kernel(a, b, 120.0, 260.6, -30.0, 0.12, 0.5) for a, b in zip(d, v)])
    # same expression, same operation order: equal to the last bit
    np.testing.assert_array_equal(py, comp)
    np.testing.assert_allclose(sg.spring_force(d, FULL) + sg.damping_force(v, FULL), py, rtol=1e-15, atol=1e-12)
    # a smooth (no dry friction, no stop) cubic + quadratic decay: DOP853 against compiled RK4
    shoe = FULL.with_(coulomb_friction=0.0, stiction_force=None, restitution=0.0)
    t = np.linspace(0.0, 3.0, 301)
    d0 = sg.rest_deflection(140.0, shoe)
    traj = sg.simulate(shoe, sg.LoadProtocol.step(0.5, 140.0, 130.0), 3.0, d0=d0)
    rk = sg.free_response(shoe, 130.0, 0.5, d0, t)
    # 5e-9 m: the RK4 at 400 steps a period is ~1e-9 of a 40 mm swing (test_shoegear)
    np.testing.assert_allclose(rk, traj(t)[0], atol=5e-9)
    # and the closed form (linear viscous) against DOP853
    lin = FULL.with_(cubic_stiffness=0.0, quadratic_damping=0.0, coulomb_friction=0.0, stiction_force=None)
    arc = sg._LinearArc(lin, 130.0 - lin.threshold_force, 0.0, 0.05, 0.0)
    traj = sg.simulate(lin, sg.LoadProtocol.constant(130.0), 2.0, d0=0.05, method="numeric")
    tt = np.linspace(0.0, 1.0, 51)
    np.testing.assert_allclose(arc(tt)[0], traj(tt)[0], atol=1e-8)  # 1e-8 m: DOP853 at rtol 1e-10
    assert math.isclose(sg.restoring_force(0.0, 0.0, FULL), 120.0)
