"""The paper rail in OpenSeesPy: moving force and moving oscillator (run in OpenSeesPy's own venv).

Called by ``bench_opensees.py`` as ``python peer_opensees.py CONFIG.json OUT.npz``; imports
nothing from shoerig (numpy and openseespy only), so the rail, its matrices, the load vector and
the time integration are OpenSees's own:

- rail: 2-D ``elasticBeamColumn`` elements (Euler–Bernoulli, ``-cMass`` consistent mass) on the
  same node positions as shoerig (the ends, the supports, the intervals cut into equal elements no
  longer than ``element_length``), axial DOFs fixed; each support a ``zeroLength`` element with an
  ``Elastic`` material in the vertical direction to a fixed ground node;
- integration: ``Newmark`` γ = 1/2, β = 1/4 (average acceleration), ``Linear`` algorithm,
  ``BandSPD`` system, one ``analyze(1, h)`` per step of the same length h as shoerig's;
- moving load: every step the previous load pattern is removed and a new ``Plain`` pattern with a
  ``Constant`` series puts an element point load (``eleLoad -beamPoint``) on the element under the
  contact point, at its relative position: OpenSees's fixed-end forces carry it to the nodes;
- initial state: a static analysis with the load at the start of the path (at rest, as shoerig);
- moving oscillator (``case = "shoe"``): the plate is a one-DOF Newmark (average acceleration)
  integrator here in Python: m d'' + c d' + F0 + k d = f, f = kc max(dw + N/kc - w(x) - d, 0)
  (unilateral penalty contact, flat rail), solved implicitly per step in closed form given the
  rail displacement w(x) under the contact at the new time. The rail step is loaded with the
  contact force extrapolated from the two previous steps (2 f_n - f_(n-1)), then the plate step
  takes OpenSees's w(x_(n+1)): a staggered (loosely coupled) scheme, second order in the force.
  Its interface mismatch |f_(n+1) - f*| is recorded. (The rail's own response to that mismatch
  within one step, N^T K_eff^-1 N ≈ 2e-9 m/N, is negligible beside 1/kc = 2e-5 m/N.)

Displacement w is positive in the direction the load pushes (OpenSees's +y).
"""

import json
import sys
import time
from itertools import pairwise

import numpy as np
import openseespy.opensees as ops


def mesh_nodes(length, supports, element_length):
    keys = np.unique(np.concatenate([[0.0, length], np.asarray(supports, float)]))
    nodes = [keys[0]]
    for a, b in pairwise(keys):
        n = max(1, int(np.ceil((b - a) / element_length - 1e-9)))
        nodes.extend(a + (b - a) * np.arange(1, n + 1) / n)
    return np.array(nodes)


def build(cfg):
    r = cfg["rail"]
    nodes = mesh_nodes(r["length"], r["supports"], r["element_length"])
    ops.wipe()
    ops.model("basic", "-ndm", 2, "-ndf", 3)
    E = 2.0e11
    I = r["EI"] / E
    for i, x in enumerate(nodes):
        ops.node(i + 1, float(x), 0.0)
        ops.fix(i + 1, 1, 0, 0)
    ops.geomTransf("Linear", 1)
    for e in range(len(nodes) - 1):
        ops.element("elasticBeamColumn", e + 1, e + 1, e + 2, 1.0, E, I, 1, "-mass", float(r["rhoA"]), "-cMass")
    ops.uniaxialMaterial("Elastic", 1, float(r["support_stiffness"]))
    for j, x in enumerate(r["supports"]):
        n = int(np.argmin(np.abs(nodes - x))) + 1
        g = 100000 + j
        ops.node(g, float(x), 0.0)
        ops.fix(g, 1, 1, 1)
        ops.element("zeroLength", 200000 + j, g, n, "-mat", 1, "-dir", 2)
    return nodes


class Point:
    """Hermite interpolation of the rail's w at a position (nodes e+1, e+2 in OpenSees tags)."""

    def __init__(self, nodes, x):
        e = int(min(max(np.searchsorted(nodes, x, side="right") - 1, 0), len(nodes) - 2))
        le = float(nodes[e + 1] - nodes[e])
        s = float((x - nodes[e]) / le)
        self.e, self.s = e, s
        self.w = (1 - 3 * s**2 + 2 * s**3, le * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3, le * (s**3 - s**2))

    def __call__(self):
        a, b = self.e + 1, self.e + 2
        w = self.w
        return (w[0] * ops.nodeDisp(a, 2) + w[1] * ops.nodeDisp(a, 3)
                + w[2] * ops.nodeDisp(b, 2) + w[3] * ops.nodeDisp(b, 3))


def put_load(tag, pt, f):
    ops.timeSeries("Constant", tag)
    ops.pattern("Plain", tag, tag)
    ops.eleLoad("-ele", pt.e + 1, "-type", "-beamPoint", float(f), float(pt.s))


def drop_load(tag):
    ops.remove("loadPattern", tag)
    ops.remove("timeSeries", tag)


def static_at(pt, f, tag):
    """Static analysis with f at pt; leaves the displacements as the committed state."""
    put_load(tag, pt, f)
    ops.wipeAnalysis()
    ops.constraints("Plain")
    ops.numberer("RCM")
    ops.system("BandSPD")
    ops.algorithm("Linear")
    ops.integrator("LoadControl", 1.0)
    ops.analysis("Static")
    if ops.analyze(1) != 0:
        raise RuntimeError("static analysis failed")
    w = pt()
    drop_load(tag)
    return w


def one_pass(cfg, speed):
    s = cfg.get("shoe")
    nodes = build(cfg)
    v = float(speed)
    x0, x1 = 0.0, float(nodes[-1])
    n = max(1, int(np.ceil((x1 - x0) / v / cfg["time_step"] - 1e-9)))
    h = (x1 - x0) / v / n
    xs = x0 + v * h * np.arange(n + 1)
    outs = [Point(nodes, x) for x in cfg["output_points"]]
    P = float(cfg["force"])
    shoe = cfg["case"] == "shoe"
    t_start = time.perf_counter()
    pt = Point(nodes, x0)
    if shoe:
        m, k, F0, c, kc = s["mass"], s["stiffness"], s["threshold"], s["damping"], s["contact_stiffness"]
        A = (P - F0) / k + P / kc           # working deflection + nominal penetration
        gs0 = static_at(pt, 1.0, 1)         # static compliance under the start point [m/N]
        ops.wipe()
        nodes = build(cfg)
        f = kc * (A + F0 / k) / (1.0 + kc * gs0 + kc / k)
        d, dv, da = (f - F0) / k, 0.0, 0.0
        S = 4 * m / h**2 + k + 2 * c / h
    else:
        f = P
    static_at(pt, f, 1)
    ops.wipeAnalysis()
    ops.setTime(0.0)
    ops.constraints("Plain")
    ops.numberer("RCM")
    ops.system("BandSPD")
    ops.algorithm("Linear")
    ops.integrator("Newmark", 0.5, 0.25)
    ops.analysis("Transient")
    F = np.empty(n + 1)
    D = np.empty(n + 1)
    U = np.empty((n + 1, len(outs)))
    Wc = np.empty(n + 1)
    mism = np.zeros(n + 1)
    F[0], D[0] = f, (d if shoe else np.nan)
    U[0] = [o() for o in outs]
    Wc[0] = pt()
    f_prev = f
    tag = 1
    for i in range(1, n + 1):
        pt = Point(nodes, float(xs[i]))
        fstar = (2 * F[i - 1] - f_prev) if (shoe and i > 1) else F[i - 1]
        if i > 1:
            drop_load(tag)
        tag += 1
        put_load(tag, pt, fstar)
        if ops.analyze(1, h) != 0:
            raise RuntimeError(f"step {i} failed")
        w = pt()
        if shoe:
            Ae = A - w
            b = m * (4 * (d + h * dv) / h**2 + da) - F0 + c * (2 * d / h + dv)
            dn = (b + kc * Ae) / (S + kc)
            if Ae - dn <= 0:
                dn = b / S
            vn = 2 * (dn - d) / h - dv
            da = 4 * (dn - d - h * dv) / h**2 - da
            d, dv = dn, vn
            fn = kc * max(Ae - d, 0.0)
            mism[i] = fn - fstar
            f_prev = F[i - 1]
            F[i], D[i] = fn, d
        else:
            F[i] = P
            D[i] = np.nan
        Wc[i] = w
        U[i] = [o() for o in outs]
    wall = time.perf_counter() - t_start
    return {"t": h * np.arange(n + 1), "x": xs, "f": F, "d": D, "u": U, "w_contact": Wc, "mismatch": mism,
            "h": h, "wall_s": wall, "nodes": nodes}


def rail_check(cfg, x=5.03):
    """First six eigenfrequencies [Hz] and the static deflection of every node under the force at x."""
    nodes = build(cfg)
    lam = np.asarray(ops.eigen("-fullGenLapack", 6))
    ops.wipeAnalysis()
    static_at(Point(nodes, x), cfg["force"], 1)
    w_static = [ops.nodeDisp(i + 1, 2) for i in range(len(nodes))]
    return {"freq_hz": np.sqrt(lam) / (2 * np.pi), "static_x_m": x, "static_w": np.array(w_static)}


def main():
    with open(sys.argv[1]) as fh:
        cfg = json.load(fh)
    out = {"openseespy_version": ops.version()}
    if cfg["case"] == "force":
        out.update({f"check/{k}": v for k, v in rail_check(cfg).items()})
    for sp in cfg["speeds"]:
        res = one_pass(cfg, sp)
        for key, val in res.items():
            out[f"{sp:g}/{key}"] = np.asarray(val)
    np.savez(sys.argv[2], **out)


if __name__ == "__main__":
    main()
