"""The paper's analytical model (§2–4): a shoegear riding a simply supported beam, by modes.

Beam ``u(x, t) = Σ φ_i(x) ξ_i(t)``, ``φ_i = sin(iπx/L)`` (Eq. 9); the shoe is a
mass ``m`` on a spring ``k_s = k/l²`` with preload ``N`` that keeps contact,
``μ(t) = u(vt, t)`` (Eq. 4, without the Dirac factor). Derived afresh from
Lagrange's equations (Eqs. 7–16); with ``a_i = φ_i(vt)``,
``b_i = v φ_i'(vt)`` and ``μ̈ = Σ a_j ξ̈_j + 2 b_j ξ̇_j + ḃ_j ξ_j``
(``ḃ_j = v² φ_j''(vt)``), the i-th equation divided by L/2 is

.. math::

    ρA\\,\\ddot ξ_i + \\frac{2m}{L} a_i \\ddot μ + \\frac{2c}{L} a_i \\dot μ
    + EI (iπ/L)^4 ξ_i + \\frac{2 k_s}{L} a_i μ = \\frac{2N}{L} a_i.

Against the printed Eq. (17): the mass-coupling factor is ``2m/L`` (not
``2m/l``, as REFERENCE_VALUES notes), and the ``v²`` term carries
``sin·sin`` (``a_i ḃ_j``), not ``cos·cos``: the ``∂T/∂ξ_i`` terms cancel
against part of ``d/dt ∂T/∂ξ̇_i``. The contact force (Eq. 19 as intended)
is what the shoe's own equation leaves:
``f_c = N - k_s μ - c μ̇ - m μ̈``.

Time integration: Newmark-β (β = 1/4, γ = 1/2, Eqs. 20–21) with the
time-varying ``M(t), C(t), K(t)`` evaluated at the new time level.

Units: SI.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["ModalSystem", "ModalResult", "simulate_modal", "TABLE1"]


@dataclass(frozen=True)
class ModalSystem:
    """Beam and shoe of the analytical model.

    Attributes
    ----------
    mass_per_length : float
        ρA [kg/m].
    bending_stiffness : float
        EI [N m²].
    span : float
        L [m].
    shoe_mass : float
        m [kg].
    shoe_stiffness : float
        Plate-equivalent k_s = k/l² [N/m].
    shoe_damping : float
        Plate-equivalent c [N s/m].
    preload : float
        N [N].
    """

    mass_per_length: float
    bending_stiffness: float
    span: float
    shoe_mass: float
    shoe_stiffness: float
    shoe_damping: float
    preload: float

    def __post_init__(self):
        if min(self.mass_per_length, self.bending_stiffness, self.span, self.shoe_mass) <= 0:
            raise ParameterError("ModalSystem: ρA, EI, L and m must be positive")


#: Table 1 of the paper: rotational stiffness 164 N·m/rad on an arm of 0.454 m
TABLE1 = ModalSystem(mass_per_length=14.5, bending_stiffness=7.67e5, span=4.8, shoe_mass=4.0,
                     shoe_stiffness=164.0 / 0.454**2, shoe_damping=0.0, preload=130.0)


@dataclass
class ModalResult:
    """Time histories of one pass.

    Attributes
    ----------
    t : ndarray
        Time [s] from the shoe's entry at x = 0.
    xi : ndarray (n_steps, n_modes)
        Modal coordinates [m].
    contact_force : ndarray
        f_c [N].
    shoe_displacement : ndarray
        μ = u(vt, t) [m].
    """

    t: np.ndarray
    xi: np.ndarray
    contact_force: np.ndarray
    shoe_displacement: np.ndarray
    system: ModalSystem
    speed: float
    xi_acc: np.ndarray | None = None

    def acceleration(self, x):
        """Beam acceleration ∂²u/∂t² [m/s²] at a position x [m], for every step."""
        i = np.arange(1, self.xi.shape[1] + 1)
        return self.xi_acc @ np.sin(i * np.pi * x / self.system.span)

    def deflection(self, x):
        """Beam deflection u(x, t) [m] at a position x [m], for every step."""
        i = np.arange(1, self.xi.shape[1] + 1)
        return self.xi @ np.sin(i * np.pi * x / self.system.span)


def simulate_modal(system: ModalSystem, speed: float, *, modes: int = 3, steps: int = 1000) -> ModalResult:
    """One pass of the shoe over the span (paper §3–4).

    Parameters
    ----------
    system : ModalSystem
    speed : float
        v [m/s].
    modes : int
        n [-].
    steps : int
        Time steps over the pass L/v (the paper uses 1000).
    """
    if speed <= 0 or modes < 1 or steps < 10:
        raise ParameterError("simulate_modal: speed > 0, modes >= 1, steps >= 10")
    s = system
    L, v, m, c, ks, N = s.span, float(speed), s.shoe_mass, s.shoe_damping, s.shoe_stiffness, s.preload
    i = np.arange(1, modes + 1)
    w = i * np.pi / L
    kb = s.bending_stiffness * w**4
    T = L / v
    t = np.linspace(0.0, T, steps + 1)
    dt = t[1] - t[0]
    beta, gamma = 0.25, 0.5

    def mats(tt):
        a = np.sin(w * v * tt)
        b = v * w * np.cos(w * v * tt)
        bd = -(v * w) ** 2 * a
        M = s.mass_per_length * np.eye(modes) + (2 * m / L) * np.outer(a, a)
        C = (4 * m / L) * np.outer(a, b) + (2 * c / L) * np.outer(a, a)
        K = np.diag(kb) + (2 * m / L) * np.outer(a, bd) + (2 * c / L) * np.outer(a, b) + (2 * ks / L) * np.outer(a, a)
        F = (2 * N / L) * a
        return M, C, K, F, a, b, bd

    xi = np.zeros((len(t), modes))
    xd = np.zeros(modes)
    M, C, K, F, *_ = mats(0.0)
    xa = np.linalg.solve(M, F - C @ xd - K @ xi[0])
    acc = [xa]
    vel = [xd]
    for n in range(len(t) - 1):
        M, C, K, F, *_ = mats(t[n + 1])
        xp = xi[n] + dt * vel[-1] + (0.5 - beta) * dt**2 * acc[-1]
        vp = vel[-1] + (1 - gamma) * dt * acc[-1]
        xa = np.linalg.solve(M + gamma * dt * C + beta * dt**2 * K, F - C @ vp - K @ xp)
        xi[n + 1] = xp + beta * dt**2 * xa
        vel.append(vp + gamma * dt * xa)
        acc.append(xa)
    acc = np.array(acc)
    vel = np.array(vel)
    a = np.sin(np.outer(v * t, w))
    b = v * w * np.cos(np.outer(v * t, w))
    bd = -(v * w) ** 2 * a
    mu = np.sum(a * xi, axis=1)
    mud = np.sum(a * vel + b * xi, axis=1)
    mudd = np.sum(a * acc + 2 * b * vel + bd * xi, axis=1)
    fc = N - ks * mu - c * mud - m * mudd
    return ModalResult(t, xi, fc, mu, system, v, acc)
