"""Rail finite elements against textbook closed forms."""

import math

import numpy as np
import pytest
import scipy.linalg as sla

from shoerig.errors import ParameterError
from shoerig.sim.fem import build_rail, element_matrices, hermite_shape

EI, RHOA, L = 7.67e5, 14.5, 4.8  # Table 1


def test_element_matrices_are_symmetric_and_rigid_body_free():
    K, M = element_matrices(EI, RHOA, 0.3)
    np.testing.assert_allclose(K, K.T)
    np.testing.assert_allclose(M, M.T)  # the printed Eq. (25) is not (−23l): a typo
    # rigid translation and rotation carry no strain energy
    for mode in (np.array([1, 0, 1, 0.0]), np.array([0, 1, 0.3, 1.0])):
        np.testing.assert_allclose(K @ mode, 0, atol=1e-6)
    r = np.array([1, 0, 1, 0.0])
    assert r @ M @ r == pytest.approx(RHOA * 0.3, rel=1e-12)  # a rigid translation carries the element's mass


def test_static_midspan_deflection_of_a_pinned_span():
    rail = build_rail(L, EI, RHOA, [0.0, L], np.inf, element_length=0.3)
    f = np.zeros(2 * len(rail.nodes))
    mid = int(np.argmin(np.abs(rail.nodes - L / 2)))
    f[2 * mid] = 130.0
    u = np.zeros_like(f)
    u[rail.free] = sla.solve(rail.K.toarray(), f[rail.free])
    # cubic elements are exact for point loads at nodes: P L³ / 48 EI = 0.39 mm
    assert u[2 * mid] == pytest.approx(130.0 * L**3 / (48 * EI), rel=1e-9)


def test_natural_frequencies_of_a_pinned_span():
    rail = build_rail(L, EI, RHOA, [0.0, L], np.inf, element_length=0.12)
    w2 = sla.eigh(rail.K.toarray(), rail.M.toarray(), eigvals_only=True)[:3]
    exact = [(i * math.pi / L) ** 2 * math.sqrt(EI / RHOA) for i in (1, 2, 3)]
    # consistent mass converges as h^4: 40 elements put the first three within 1e-5
    np.testing.assert_allclose(np.sqrt(w2), exact, rtol=1e-5)


def test_hermite_shape_interpolates_a_cubic_exactly():
    h = 0.4
    w = lambda x: 1 + 2 * x - 3 * x**2 + 0.5 * x**3  # noqa: E731
    dw = lambda x: 2 - 6 * x + 1.5 * x**2  # noqa: E731
    q = np.array([w(0), dw(0), w(h), dw(h)])
    s = np.linspace(0, 1, 11)
    np.testing.assert_allclose(hermite_shape(s, h) @ q, w(s * h), atol=1e-14)


def test_bad_rail_input():
    with pytest.raises(ParameterError, match="outside"):
        build_rail(10.0, EI, RHOA, [0.5, 12.0], 1e4)
    with pytest.raises(ParameterError, match="support stiffness"):
        build_rail(10.0, EI, RHOA, [0.5, 9.0], -1.0)
