"""Conductor-rail finite elements (paper §6): Hermite beam elements on elastic supports.

Each node carries a vertical displacement ``w`` [m] and a rotation ``θ``
[rad]; DOF ``2n`` is node n's ``w``, ``2n+1`` its ``θ``. The element
matrices are the Euler–Bernoulli ones of Eq. (25) — with its typo fixed:
the consistent mass matrix is symmetric, its (4,1) entry is ``-13 l``, not
``-23 l``. A support spring adds its stiffness to the translational diagonal
of its node only (Eq. 29 as intended); an infinite stiffness pins the node.

Units: SI.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import ParameterError

__all__ = ["element_matrices", "RailMesh", "build_rail", "hermite_shape"]


def element_matrices(bending_stiffness: float, mass_per_length: float, length: float):
    """Stiffness and consistent mass of one beam element (paper Eq. 25, corrected).

    Parameters
    ----------
    bending_stiffness : float
        EI [N m²].
    mass_per_length : float
        ρA [kg/m].
    length : float
        Element length l [m].

    Returns
    -------
    K, M : ndarray (4, 4)
        [N/m, N, N m] and [kg, kg m, kg m²] blocks for DOFs (w_i, θ_i, w_j, θ_j).
    """
    EI, m, h = bending_stiffness, mass_per_length, length
    K = EI / h**3 * np.array([[12, 6 * h, -12, 6 * h],
                              [6 * h, 4 * h**2, -6 * h, 2 * h**2],
                              [-12, -6 * h, 12, -6 * h],
                              [6 * h, 2 * h**2, -6 * h, 4 * h**2]], float)
    M = m * h / 420 * np.array([[156, 22 * h, 54, -13 * h],
                                [22 * h, 4 * h**2, 13 * h, -3 * h**2],
                                [54, 13 * h, 156, -22 * h],
                                [-13 * h, -3 * h**2, -22 * h, 4 * h**2]], float)
    return K, M


def hermite_shape(s, length):
    """Hermite shape functions at ``s = x/l`` in [0, 1] of an element of length l [m].

    Returns the 4 weights that give ``w(x)`` from (w_i, θ_i, w_j, θ_j).
    """
    s = np.asarray(s, float)
    return np.stack([1 - 3 * s**2 + 2 * s**3, length * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3,
                     length * (s**3 - s**2)], axis=-1)


@dataclass
class RailMesh:
    """Assembled rail.

    Attributes
    ----------
    nodes : ndarray
        Node positions [m].
    K, M : scipy.sparse.csr_matrix
        Global stiffness [N/m...] and mass [kg...] over the free DOFs.
    free : ndarray of int
        Global DOF index of each free DOF (pinned supports removed).
    """

    nodes: np.ndarray
    K: sp.csr_matrix
    M: sp.csr_matrix
    free: np.ndarray

    def element_of(self, x):
        """Element index and local coordinate s in [0, 1] of a position x [m]."""
        e = int(np.clip(np.searchsorted(self.nodes, x, side="right") - 1, 0, len(self.nodes) - 2))
        return e, (x - self.nodes[e]) / (self.nodes[e + 1] - self.nodes[e])


def build_rail(length: float, bending_stiffness: float, mass_per_length: float, supports,
               support_stiffness: float, element_length: float = 0.1) -> RailMesh:
    """Mesh and assemble a rail with supports at given positions.

    Parameters
    ----------
    length : float
        Rail length [m].
    bending_stiffness, mass_per_length : float
        EI [N m²], ρA [kg/m].
    supports : sequence of float
        Support positions [m], within [0, length]; the mesh has a node at each.
    support_stiffness : float
        Vertical stiffness of each support [N/m]; ``inf`` pins the node.
    element_length : float
        Largest element length [m].
    """
    sup = np.asarray(sorted(float(x) for x in supports))
    if length <= 0 or bending_stiffness <= 0 or mass_per_length <= 0:
        raise ParameterError("rail: length, EI and ρA must be positive")
    if sup.size and (sup.min() < 0 or sup.max() > length):
        raise ParameterError(f"rail: a support lies outside the rail (0 … {length} m)")
    if not support_stiffness > 0:
        raise ParameterError("rail: support stiffness must be positive [N/m] (inf pins)")
    # nodes: the ends, the supports, and enough in between
    keys = np.unique(np.concatenate([[0.0, length], sup]))
    nodes = [keys[0]]
    for a, b in zip(keys[:-1], keys[1:]):
        n = max(1, int(np.ceil((b - a) / element_length - 1e-9)))
        nodes.extend(a + (b - a) * np.arange(1, n + 1) / n)
    nodes = np.array(nodes)
    ndof = 2 * len(nodes)
    rows, cols, kv, mv = [], [], [], []
    for e in range(len(nodes) - 1):
        Ke, Me = element_matrices(bending_stiffness, mass_per_length, nodes[e + 1] - nodes[e])
        idx = np.arange(2 * e, 2 * e + 4)
        rows.append(np.repeat(idx, 4))
        cols.append(np.tile(idx, 4))
        kv.append(Ke.ravel())
        mv.append(Me.ravel())
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    K = sp.coo_matrix((np.concatenate(kv), (rows, cols)), shape=(ndof, ndof)).tocsr()
    M = sp.coo_matrix((np.concatenate(mv), (rows, cols)), shape=(ndof, ndof)).tocsr()
    sup_nodes = [int(np.argmin(np.abs(nodes - x))) for x in sup]
    fixed = []
    if np.isinf(support_stiffness):
        fixed = [2 * n for n in sup_nodes]
    else:
        K = K + sp.coo_matrix((np.full(len(sup_nodes), support_stiffness),
                               ([2 * n for n in sup_nodes], [2 * n for n in sup_nodes])), shape=(ndof, ndof))
    free = np.setdiff1d(np.arange(ndof), fixed)
    K = sp.csr_matrix(K)[free][:, free]
    M = sp.csr_matrix(M)[free][:, free]
    return RailMesh(nodes, K.tocsr(), M.tocsr(), free)
