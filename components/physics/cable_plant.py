"""CDPR plant whose cables have mass: each cable a chain of N lumped masses (docs/cable-plant.md).

The end-effector, winches, exit points and cable law are those of :mod:`.plant` (paper eqs. 1,
5, 7, 8). Cable i runs from its exit point P_0 = b_i through N nodes P_1 .. P_N to the EE,
P_{N+1} = x, in N + 1 segments. The unstretched length l_u = l0 + r (q0 - q) paid out by the
winch is shared equally, l = l_u / (N + 1) per segment, and segment s (from P_s down to
P_{s+1}, length L_s, unit vector u_s pointing up, towards the winch) pulls with the paper's law

    T_s = max(0, ES (L_s - l) / L_s + c_s (dL_s/dt - dl/dt)),   c_s = (N + 1) c_damp,

so that a straight chain has exactly CdprPlant's tension ES (L - l_u) / L and damping. Each node
carries the mass of one segment, m_n = mu l, mu the linear density [kg/m]; the EE carries, on
top of m, half a segment of each cable (the other half rests on the exit pulley). Node j obeys

    m_n P_j'' = T_{j-1} u_{j-1} - T_j u_j - m_n g e_z,

the EE m_EE x'' = sum_i T_N,i u_N,i - m_EE g e_z + f_ext, and winch i
J q'' = zeta - r T_0 - f_v q', T_0 the tension at the exit point. The node masses follow l_u at
the start of each internal step (the cable paid out between steps enters at rest).

The axial modes of a chain are stiff (up to 2 sqrt(ES / (l m_n)), tens of krad/s for the
paper's 1 mm cables at N = 8, and unbounded as mu -> 0): the state is advanced by a two-stage,
second-order, L-stable singly diagonally implicit Runge-Kutta method (SDIRK2, :func:`step`),
so no substep is needed for stability at any N or mu. Each stage is a Newton solve: the Jacobian is block-tridiagonal along each cable, bordered by the EE and the winches,
and is solved cable by cable (block Thomas) and then for the 3 + n border unknowns (EE
position, n winch angles) of a robot with n >= 3 cables. :class:`CablePlantModel` is the model
(:mod:`.model`) a slave runs. Everything runs on plain floats, standard library only.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import NamedTuple

from . import plant
from .geometry import GeometryError
from .model import Model
from .params import RobotParams, all_finite

#: Allowed numbers of lumped masses per cable.
MIN_NODES, MAX_NODES = 1, 64
#: Newton: increments [m, rad] below which a step has converged, and iterations allowed.
NEWTON_TOL = 1e-11
NEWTON_MAX_ITER = 30
#: The static solve of the rest state: iterations allowed, the pseudo-time step [s] of the
#: node-mass damping that lets it start from slack chains, and its decay per iteration.
STATIC_MAX_ITER, STATIC_DAMPING_STEP, STATIC_DAMPING_DECAY = 200, 1e-2, 0.5


@dataclass(frozen=True)
class CableParams:
    """Robot data plus the cables' mass.

    Attributes
    ----------
    robot : RobotParams
        The robot of :mod:`.plant` (EE, winches, cable rigidity ES and damping c_damp).
    linear_density : float
        Cable mass per unstretched length mu [kg/m].
    nodes : int
        Lumped masses N per cable.
    """

    robot: RobotParams
    linear_density: float
    nodes: int

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = self.robot.problems()
        if not math.isfinite(self.linear_density) or self.linear_density <= 0.0:
            out.append(f"linear density mu = {self.linear_density!r} kg/m is out of range: "
                       "must be finite and > 0")
        if not MIN_NODES <= self.nodes <= MAX_NODES:
            out.append(f"nodes N = {self.nodes!r} is out of range: must be an integer in "
                       f"[{MIN_NODES}, {MAX_NODES}]")
        return out


class CableState(NamedTuple):
    """State of the cable plant.

    Attributes
    ----------
    y : list of 6 + 2 n floats
        EE position, EE velocity, winch angles, winch speeds (the layout of :mod:`.plant` for
        n cables, :func:`.plant.state_layout`).
    nodes : list of n lists of N 3-tuples
        Node positions P_1 .. P_N of each cable [m].
    node_v : list of n lists of N 3-tuples
        Node velocities [m/s].
    """

    y: list
    nodes: list
    node_v: list


class Locks(NamedTuple):
    """Parts held still (a brake on the winches, a clamp on the EE): their equations are
    replaced by 'does not move'."""

    ee: bool = False
    winches: bool = False


# --- 3x3 algebra on row-major 9-tuples ------------------------------------------------------
def _inv3(a):
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    c0, c3, c6 = a4 * a8 - a5 * a7, a5 * a6 - a3 * a8, a3 * a7 - a4 * a6
    d = 1.0 / (a0 * c0 + a1 * c3 + a2 * c6)
    return (c0 * d, (a2 * a7 - a1 * a8) * d, (a1 * a5 - a2 * a4) * d,
            c3 * d, (a0 * a8 - a2 * a6) * d, (a2 * a3 - a0 * a5) * d,
            c6 * d, (a1 * a6 - a0 * a7) * d, (a0 * a4 - a1 * a3) * d)


def _mm(a, b):
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


def _mv(a, v):
    return (a[0] * v[0] + a[1] * v[1] + a[2] * v[2], a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
            a[6] * v[0] + a[7] * v[1] + a[8] * v[2])


def _sub(a, b):
    return tuple(map(operator.sub, a, b))


def _add(a, b):
    return tuple(map(operator.add, a, b))


def _solve_dense(a, b):
    """Solve a x = b (Gaussian elimination, partial pivoting) for a small dense system."""
    n = len(b)
    m = [list(row) + [b[i]] for i, row in enumerate(a)]
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(m[i][k]))
        m[k], m[p] = m[p], m[k]
        piv = m[k][k]
        for i in range(k + 1, n):
            f = m[i][k] / piv
            if f:
                row, rk = m[i], m[k]
                for j in range(k, n + 1):
                    row[j] -= f * rk[j]
    x = [0.0] * n
    for k in range(n - 1, -1, -1):
        x[k] = (m[k][n] - sum(m[k][j] * x[j] for j in range(k + 1, n))) / m[k][k]
    return x


# --- one segment -----------------------------------------------------------------------------
class Segment(NamedTuple):
    """Tension and tangent of one taut or slack segment."""

    tension: float  # T [N]
    unit: tuple  # u, from the lower point towards the upper one
    length: float  # L [m]
    stiffness: float  # dT/dL [N/m], 0 if slack
    taut: bool


def segment(upper, lower, v_upper, v_lower, l, l_rate, es, c) -> Segment:
    """The paper's law on one segment: T = max(0, ES (L - l) / L + c (dL/dt - dl/dt)).

    dT/dL = ES l / L^2 for a taut segment (paper eqs. 5, 7, as in :func:`.plant.cable_tensions`).
    """
    d = (upper[0] - lower[0], upper[1] - lower[1], upper[2] - lower[2])
    L = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    u = (d[0] / L, d[1] / L, d[2] / L)
    t = es * (L - l) / L
    if c:
        rate = sum(u[k] * (v_upper[k] - v_lower[k]) for k in range(3))
        t += c * (rate - l_rate)
    if t <= 0.0:
        return Segment(0.0, u, L, 0.0, False)
    return Segment(t, u, L, es * l / (L * L), True)


def _tangent_block(s: Segment, damping: float):
    """-dF/dx of a segment on its lower point: k u u^T + (T / L)(I - u u^T), k incl. damping/g."""
    if not s.taut:
        return (0.0,) * 9
    u, g = s.unit, s.tension / s.length
    k = s.stiffness + damping - g
    return tuple(k * u[r] * u[c] + (g if r == c else 0.0) for r in range(3) for c in range(3))


# --- the implicit step ------------------------------------------------------------------------
@dataclass
class _Stage:
    """One implicit solve: x = xhat + g v, v = vhat + g a (BDF), or a static solve (g = inf)."""

    cp: CableParams
    u: tuple  # zeta (n), f_ext (3)
    locks: Locks
    c1: float  # 1 / g  (0 for a static solve)
    c2: float  # 1 / g^2
    x_hat: CableState  # predicted positions and velocities (xhat, vhat)
    node_mass: tuple  # m_n per cable
    ee_mass: float
    #: a static solve damped by the node masses: x_hat follows the iterate, so the inertia
    #: only adds m_n c2 to the Jacobian (holds slack chains that have no stiffness yet)
    static: bool = False

    def velocity(self, x, x_hat):
        """v = c1 (x - xhat) of a 3-vector."""
        c1 = self.c1
        return (c1 * (x[0] - x_hat[0]), c1 * (x[1] - x_hat[1]), c1 * (x[2] - x_hat[2]))

    def rates(self, q, q_hat):
        """qd = c1 (q - qhat) of the n winch angles."""
        c1 = self.c1
        return tuple(c1 * (a - b) for a, b in zip(q, q_hat))

    def inertia(self, mass, x, x_hat, v_hat):
        """m a with a = c2 (x - xhat) - c1 vhat, of a 3-vector."""
        c1, c2 = self.c1, self.c2
        return (mass * (c2 * (x[0] - x_hat[0]) - c1 * v_hat[0]),
                mass * (c2 * (x[1] - x_hat[1]) - c1 * v_hat[1]),
                mass * (c2 * (x[2] - x_hat[2]) - c1 * v_hat[2]))


def _cable_segments(st: _Stage, i: int, x, v, q, qd, nodes, node_v):
    """Segments 0..N of cable i at positions (x, nodes) and velocities."""
    p, n = st.cp.robot, st.cp.nodes
    l = (p.l0[i] + p.r[i] * (p.q0[i] - q[i])) / (n + 1)
    l_rate = -p.r[i] * qd[i] / (n + 1)
    c = p.damping * (n + 1)
    pts = [p.b[i], *nodes[i], x]
    vel = [(0.0, 0.0, 0.0), *node_v[i], v]
    return [segment(pts[s], pts[s + 1], vel[s], vel[s + 1], l, l_rate, p.es, c)
            for s in range(n + 1)]


def _node_residuals(st: _Stage, z: CableState, segs) -> list:
    """m_n a_j - T_{j-1} u_{j-1} + T_j u_j + m_n g e_z of every node, per cable."""
    h, g = st.x_hat, st.cp.robot.gravity
    out = []
    for i in range(st.cp.robot.n):
        m, sg = st.node_mass[i], segs[i]
        res = []
        for j in range(st.cp.nodes):
            acc = st.inertia(m, z.nodes[i][j], h.nodes[i][j], h.node_v[i][j])
            up, down = sg[j].unit, sg[j + 1].unit
            ta, tb = sg[j].tension, sg[j + 1].tension
            res.append((acc[0] - ta * up[0] + tb * down[0], acc[1] - ta * up[1] + tb * down[1],
                        acc[2] - ta * up[2] + tb * down[2] + m * g))
        out.append(res)
    return out


def _evaluate(st: _Stage, z: CableState):
    """Segments and residuals (nodes, EE, winches) at iterate z (positions, q)."""
    p, n = st.cp.robot, st.cp.nodes
    nc = p.n
    h = st.x_hat
    x, q = z.y[0:3], z.y[6:6 + nc]
    v, qd = st.velocity(x, h.y[0:3]), st.rates(q, h.y[6:6 + nc])
    node_v = [[st.velocity(pj, hj) for pj, hj in zip(z.nodes[i], h.nodes[i])] for i in range(nc)]
    segs = [_cable_segments(st, i, x, v, q, qd, z.nodes, node_v) for i in range(nc)]
    r_nodes = _node_residuals(st, z, segs)
    g = p.gravity
    acc = st.inertia(st.ee_mass, x, h.y[0:3], h.y[3:6])
    f = [st.u[nc + k] + sum(segs[i][n].tension * segs[i][n].unit[k] for i in range(nc))
         for k in range(3)]
    f[2] -= st.ee_mass * g
    r_ee = tuple(acc[k] - f[k] for k in range(3))
    r_q = tuple(p.inertia[i] * (st.c2 * (q[i] - h.y[6 + i]) - st.c1 * h.y[6 + nc + i])
                + p.friction[i] * qd[i] - st.u[i] + p.r[i] * segs[i][0].tension
                for i in range(nc))
    return segs, r_nodes, r_ee, r_q


class _CableFactor(NamedTuple):
    """Block-Thomas factors of one cable's node block A, and A^-1 of its border columns."""

    g_inv: list  # G_j^-1
    s: list  # tangent blocks S_0 .. S_N
    y_border: list  # per node, the 4 columns A^-1 [B_EE (3), b_q]
    gq_end: float  # dT_N/dq
    w: tuple  # dR_q/dP_1
    dqq: float  # dR_q/dq


def _thomas_forward(g_inv, s, cols_by_node):
    """Forward sweep r'_j = r_j + S_{j-1} G_{j-1}^-1 r'_{j-1} on lists of columns."""
    out = [cols_by_node[0]]
    for j in range(1, len(cols_by_node)):
        m = _mm(s[j], g_inv[j - 1])
        out.append([_add(c, _mv(m, p)) for c, p in zip(cols_by_node[j], out[-1])])
    return out


def _thomas_back(g_inv, s, fwd):
    """Back substitution y_j = G_j^-1 (r'_j + S_j y_{j+1})."""
    n = len(fwd)
    y = [None] * n
    y[n - 1] = [_mv(g_inv[n - 1], c) for c in fwd[n - 1]]
    for j in range(n - 2, -1, -1):
        y[j] = [_mv(g_inv[j], _add(c, _mv(s[j + 1], yc))) for c, yc in zip(fwd[j], y[j + 1])]
    return y


def _factor_cable(st: _Stage, i: int, segs) -> _CableFactor:
    p, n = st.cp.robot, st.cp.nodes
    c_seg = p.damping * (n + 1) * st.c1
    s = [_tangent_block(sg, c_seg) for sg in segs]
    mass = st.node_mass[i] * st.c2
    g_inv = []
    for j in range(n):
        d = tuple(a + b + (mass if k in (0, 4, 8) else 0.0)
                  for k, (a, b) in enumerate(zip(s[j], s[j + 1])))
        if j:
            d = _sub(d, _mm(_mm(s[j], g_inv[-1]), s[j]))
        g_inv.append(_inv3(d))
    free_q = not st.locks.winches
    gq = [((p.es / sg.length + c_seg) * p.r[i] / (n + 1) if sg.taut and free_q else 0.0)
          for sg in segs]
    zero = (0.0, 0.0, 0.0)
    cols = []
    for j in range(n):
        b_q = tuple(-gq[j] * segs[j].unit[k] + gq[j + 1] * segs[j + 1].unit[k] for k in range(3))
        b_ee = [tuple(-s[n][3 * k + c] for k in range(3)) for c in range(3)] if j == n - 1 \
            else [zero, zero, zero]
        cols.append([*b_ee, b_q])
    y_border = _thomas_back(g_inv, s, _thomas_forward(g_inv, s, cols))
    k0 = segs[0].stiffness + c_seg if segs[0].taut and free_q else 0.0
    w = tuple(-p.r[i] * k0 * segs[0].unit[k] for k in range(3))
    dqq = (p.inertia[i] * st.c2 + p.friction[i] * st.c1 + p.r[i] * gq[0]) if free_q else 1.0
    return _CableFactor(g_inv, s, y_border, gq[n], w, dqq)


def _border_matrix(st: _Stage, segs, factors):
    """The (3 + n)x(3 + n) system in (dx, dq) after the nodes are eliminated."""
    n = st.cp.nodes
    size = 3 + len(factors)
    a = [[0.0] * size for _ in range(size)]
    if st.locks.ee:
        for k in range(3):
            a[k][k] = 1.0
    else:
        for k in range(3):  # the static solve damps the nodes only: the EE hangs taut
            a[k][k] = 0.0 if st.static else st.ee_mass * st.c2
        for i, f in enumerate(factors):
            s_n, y_n = f.s[n], f.y_border[n - 1]
            for c in range(3):
                col = _add(s_n[c::3], _mv(s_n, y_n[c]))
                for k in range(3):
                    a[k][c] += col[k]
            col_q = _mv(s_n, y_n[3])
            for k in range(3):
                a[k][3 + i] += col_q[k] - f.gq_end * segs[i][n].unit[k]
    for i, f in enumerate(factors):
        y_1 = f.y_border[0]
        for c in range(3):
            a[3 + i][c] = -sum(f.w[k] * y_1[c][k] for k in range(3))
        a[3 + i][3 + i] = f.dqq - sum(f.w[k] * y_1[3][k] for k in range(3))
    return a


def _newton_update(st, factors, border, r_nodes, r_ee, r_q):
    """Increments (dx, dq, node increments) of one Newton iteration."""
    n = st.cp.nodes
    y_r = []
    for i, f in enumerate(factors):
        cols = [[tuple(-v for v in r)] for r in r_nodes[i]]
        y_r.append([c[0] for c in _thomas_back(f.g_inv, f.s, _thomas_forward(f.g_inv, f.s, cols))])
    rhs = [0.0] * (3 + len(factors))
    for i, f in enumerate(factors):
        if not st.locks.ee:
            rhs[0:3] = _add(rhs[0:3], _mv(f.s[n], y_r[i][n - 1]))
        rhs[3 + i] = (0.0 if st.locks.winches else -r_q[i]) - sum(
            f.w[k] * y_r[i][0][k] for k in range(3))
    if not st.locks.ee:
        rhs[0:3] = _sub(rhs[0:3], r_ee)
    z = _solve_dense(border, rhs)
    dx, dq = z[0:3], z[3:]
    d_nodes = []
    for i, f in enumerate(factors):
        d_nodes.append([tuple(y_r[i][j][k] - sum(f.y_border[j][c][k] * dx[c] for c in range(3))
                              - f.y_border[j][3][k] * dq[i] for k in range(3))
                        for j in range(n)])
    return dx, dq, d_nodes


def _apply(z: CableState, dx, dq, d_nodes) -> CableState:
    nc = len(dq)
    y = list(z.y)
    y[0:3] = [a + b for a, b in zip(y[0:3], dx)]
    y[6:6 + nc] = [a + b for a, b in zip(y[6:6 + nc], dq)]
    nodes = [[_add(p, d) for p, d in zip(z.nodes[i], d_nodes[i])] for i in range(nc)]
    return CableState(y, nodes, z.node_v)


class _Jacobian(NamedTuple):
    """A factored Newton matrix: the cables' block-Thomas factors and the (3 + n)x(3 + n)
    border system."""

    factors: list
    border: list


def _solve(st: _Stage, z: CableState, jacobian: _Jacobian | None = None):
    """Newton on the stage equations from z, with ``jacobian`` (else one factored at z) kept
    while it converges and refreshed every few iterations; returns (solution, the Jacobian)."""
    for it in range(STATIC_MAX_ITER if st.static else NEWTON_MAX_ITER):
        if st.static:  # the damping fades: Newton's own convergence once the chains hang
            st.x_hat, st.c2 = z, st.c2 * STATIC_DAMPING_DECAY
        segs, r_nodes, r_ee, r_q = _evaluate(st, z)
        if st.static or jacobian is None or (it and it % 4 == 0):
            factors = [_factor_cable(st, i, segs[i]) for i in range(len(segs))]
            jacobian = _Jacobian(factors, _border_matrix(st, segs, factors))
        try:
            dx, dq, d_nodes = _newton_update(st, jacobian.factors, jacobian.border, r_nodes,
                                             r_ee, r_q)
        except ZeroDivisionError:
            raise GeometryError("the cable plant's Newton matrix is singular (a cable and its "
                                "nodes are slack with no mass to hold them)") from None
        z = _apply(z, dx, dq, d_nodes)
        worst = max(max(map(abs, dx)), max(map(abs, dq)),
                    max((abs(c) for cable in d_nodes for d in cable for c in d), default=0.0))
        if not math.isfinite(worst):
            break
        if worst < NEWTON_TOL:
            return z, jacobian
    raise GeometryError(f"the cable plant's Newton iteration did not converge in "
                        f"{it + 1} iterations (last increment {worst:.3e})")


# --- public API -------------------------------------------------------------------------------
def masses(q, cp: CableParams) -> tuple[tuple[float, ...], float]:
    """Node mass m_n = mu l_u / (N + 1) of each cable [kg], and the EE's mass with half a
    segment of each cable [kg]."""
    l_u = plant.unstretched_length(q, cp.robot)
    node = tuple(cp.linear_density * l / (cp.nodes + 1) for l in l_u)
    return node, cp.robot.mass + 0.5 * sum(node)


def rest_state(q, cp: CableParams, f_ext=None, ee=None) -> CableState:
    """State at rest for winch angles q: EE and every node in static equilibrium under gravity
    and f_ext, all speeds zero (Newton from the massless chain's straight equilibrium); with
    ``ee`` (a position [m]) the EE is held there and only the nodes settle."""
    p, n = cp.robot, cp.nodes
    q = [float(v) for v in q]
    f_ext = (0.0, 0.0, 0.0) if f_ext is None else tuple(float(f) for f in f_ext)
    x = (plant.static_equilibrium(plant.unstretched_length(q, p), p, f_ext) if ee is None
         else tuple(float(c) for c in ee))
    l_u = plant.unstretched_length(q, p)
    nodes = [_hanging_guess(p.b[i], x, l_u[i], n) for i in range(p.n)]
    still = [[(0.0, 0.0, 0.0)] * n for _ in range(p.n)]
    z = CableState([*x, 0.0, 0.0, 0.0, *q, *([0.0] * p.n)], nodes, still)
    node_mass, ee_mass = masses(q, cp)
    c2 = STATIC_DAMPING_STEP ** -2
    st = _Stage(cp, (*([0.0] * p.n), *f_ext), Locks(ee=ee is not None, winches=True), 0.0, c2,
                z, node_mass, ee_mass, static=True)
    return _solve(st, z)[0]


def _hanging_guess(top, bottom, l_u, n):
    """Nodes on the chord c from ``top`` to ``bottom``; if the cable is longer than c, lowered
    on a parabola of sag d whose arc length c + 8 d^2 / 3c exceeds l_u a little (taut segments
    for Newton to start from)."""
    chord = math.dist(top, bottom)
    extra = 1.001 * max(0.0, l_u - chord)
    sag = math.sqrt(3.0 * chord * extra / 8.0)
    out = []
    for j in range(n):
        t = (j + 1) / (n + 1)
        out.append(tuple(top[k] + (bottom[k] - top[k]) * t - (4.0 * sag * t * (1 - t) if k == 2 else 0.0)
                         for k in range(3)))
    return out


#: Alexander's gamma: SDIRK2 with it is L-stable and stiffly accurate.
GAMMA = 1.0 - math.sqrt(0.5)


def _positions_velocities(state: CableState):
    """Positions (EE, winch angles, nodes) and velocities of a state, as two flat lists."""
    y, nc = state.y, len(state.nodes)
    pos = [*y[0:3], *y[6:6 + nc], *(c for cable in state.nodes for pt in cable for c in pt)]
    vel = [*y[3:6], *y[6 + nc:6 + 2 * nc],
           *(c for cable in state.node_v for pt in cable for c in pt)]
    return pos, vel


def _state_of(pos, vel, nodes: int, cables: int) -> CableState:
    """Inverse of :func:`_positions_velocities` for ``cables`` cables of ``nodes`` nodes."""
    def chains(flat):
        pts = [tuple(flat[3 * k:3 * k + 3]) for k in range(cables * nodes)]
        return [pts[i * nodes:(i + 1) * nodes] for i in range(cables)]

    end = 3 + cables
    return CableState([*pos[0:3], *vel[0:3], *pos[3:end], *vel[3:end]], chains(pos[end:]),
                      chains(vel[end:]))


def _stage(hat: CableState, g: float, u, cp: CableParams, locks: Locks, guess: CableState,
           mass, jacobian: _Jacobian | None = None):
    """Solve Y = hat + g f(Y) (positions x = xhat + g v, velocities v = vhat + g a); returns
    Y and the Jacobian used (both stages of a step share g, so the second may reuse it)."""
    st = _Stage(cp, tuple(u), locks, 1.0 / g, 1.0 / (g * g), hat, *mass)
    z, jacobian = _solve(st, guess, jacobian)
    pos, _ = _positions_velocities(z)
    pos_hat, _ = _positions_velocities(hat)
    return (_state_of(pos, [(a - b) / g for a, b in zip(pos, pos_hat)], cp.nodes, cp.robot.n),
            jacobian)


def step(state: CableState, h: float, u, cp: CableParams, locks: Locks = Locks()) -> CableState:
    """Advance by h with the torques and force u = (zeta, f_ext) held, by the two-stage SDIRK2
    of Alexander (1977), gamma = 1 - 1/sqrt(2):

        Y1 = y_n + gamma h f(Y1),   y_{n+1} = Y2 = y_n + (1 - gamma) h f(Y1) + gamma h f(Y2).

    One-step, so a torque that changes at every communication point costs no order (a
    multistep method such as BDF2 would see a kink at each and fall to first order).

    Raises
    ------
    GeometryError
        If the Newton iteration fails.
    """
    mass = masses(state.y[6:6 + cp.robot.n], cp)
    g = GAMMA * h
    y1, jacobian = _stage(state, g, u, cp, locks, _predict(state, g, locks), mass)
    pos, vel = _positions_velocities(state)
    _, vel1 = _positions_velocities(y1)
    c = (1.0 - GAMMA) * h
    hat = _state_of([p + c * v for p, v in zip(pos, vel1)],
                    [v + c * (v1 - v) / g for v, v1 in zip(vel, vel1)], cp.nodes, cp.robot.n)
    return _stage(hat, g, u, cp, locks, _predict(state, h, locks), mass, jacobian)[0]


def _predict(state: CableState, h: float, locks: Locks) -> CableState:
    """Explicit Euler guess for the positions (x + h v), velocities kept."""
    y, nc = list(state.y), len(state.nodes)
    if not locks.ee:
        y[0:3] = [y[k] + h * y[3 + k] for k in range(3)]
    if not locks.winches:
        y[6:6 + nc] = [y[6 + k] + h * y[6 + nc + k] for k in range(nc)]
    nodes = [[tuple(p[k] + h * w[k] for k in range(3)) for p, w in zip(state.nodes[i], state.node_v[i])]
             for i in range(nc)]
    return CableState(y, nodes, state.node_v)


def tensions(state: CableState, cp: CableParams) -> list[list[float]]:
    """Tension [N] of every segment of each cable, from the exit point (segment 0) down."""
    y, nc = state.y, cp.robot.n
    st = _Stage(cp, (0.0,) * (nc + 3), Locks(), 0.0, 0.0, state, (0.0,) * nc, 0.0)
    q, qd = y[6:6 + nc], y[6 + nc:6 + 2 * nc]
    return [[s.tension for s in _cable_segments(st, i, y[0:3], y[3:6], q, qd,
                                                state.nodes, state.node_v)]
            for i in range(nc)]


def mechanical_energy(state: CableState, cp: CableParams) -> float:
    """Kinetic + gravity + strain energy [J] (at fixed winches the paper's law has the strain
    potential ES (dl - l ln(L / l)) per segment; see :func:`.plant.strain_energy`)."""
    p = cp.robot
    y, nc = state.y, cp.robot.n
    q, qd = y[6:6 + nc], y[6 + nc:6 + 2 * nc]
    node_mass, ee_mass = masses(q, cp)
    ke = 0.5 * ee_mass * sum(c * c for c in y[3:6])
    ke += 0.5 * sum(J * w * w for J, w in zip(p.inertia, qd))
    pe = ee_mass * p.gravity * y[2]
    for i in range(nc):
        ke += 0.5 * node_mass[i] * sum(c * c for w in state.node_v[i] for c in w)
        pe += node_mass[i] * p.gravity * sum(pt[2] for pt in state.nodes[i])
    l_u = plant.unstretched_length(q, p)
    for i in range(nc):
        pts = [p.b[i], *state.nodes[i], y[0:3]]
        l = l_u[i] / (cp.nodes + 1)
        pe += sum(plant.segment_strain_energy(p.es, math.dist(pts[s], pts[s + 1]), l)
                  for s in range(cp.nodes + 1))
    return ke + pe


def check_state(state: CableState, cp: CableParams) -> None:
    """Raise GeometryError if the state is not finite or the EE left the region below the
    exit points."""
    plant.check_state(state.y, cp.robot)
    if not all(all_finite(c for pt in cable for c in pt) for cable in state.nodes + state.node_v):
        raise GeometryError("a cable node's position or velocity is not finite")


def flatten(state: CableState) -> list[float]:
    """The state as one list of floats (positions, then velocities)."""
    pos, vel = _positions_velocities(state)
    return pos + vel


def unflatten(values, nodes: int, cables: int = 3) -> CableState:
    """Inverse of :func:`flatten` for ``cables`` cables of N = ``nodes`` nodes each.

    Raises
    ------
    ValueError
        If ``values`` does not have the length of such a state, 2 (3 + n (1 + 3 N)).
    """
    values = [float(v) for v in values]
    half = 3 + cables * (1 + 3 * nodes)
    if len(values) != 2 * half:
        raise ValueError(f"a cable-plant state of {cables} cables with {nodes} nodes each has "
                         f"{2 * half} values, got {len(values)}")
    return _state_of(values[:half], values[half:], nodes, cables)


# --- the model a slave runs -------------------------------------------------------------------
@dataclass(frozen=True)
class CablePlantParams:
    """What :class:`CablePlantModel` runs on.

    Attributes
    ----------
    cables : CableParams
        The robot and its cables' mass.
    q_init : tuple of n floats
        Winch angles at t = 0 [rad]; the plant starts at rest in static equilibrium there.
    h_max : float
        Largest internal SDIRK2 step [s]; a step is split into equal substeps no longer.
    """

    cables: CableParams
    q_init: tuple
    h_max: float

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        return self.cables.problems()


class CablePlantModel(Model):
    """The cable-mass plant as a :class:`~.model.Model`: state a :class:`CableState`, inputs a
    :class:`~.plant.PlantInputs`, outputs those of :class:`~.plant.PlantModel` (``tau`` is the
    tension of each cable's top segment, the winch's load)."""

    def initial_state(self, inputs) -> CableState:
        p = self.params
        return rest_state(p.q_init, p.cables, inputs.f_ext)

    def advance(self, state, time, step_size, inputs) -> CableState:
        p = self.params
        u = (*inputs.zeta, *inputs.f_ext)
        n = plant.substeps(step_size, p.h_max)
        for _ in range(n):
            state = step(state, step_size / n, u, p.cables)
        check_state(state, p.cables)
        return state

    def outputs(self, state, inputs) -> dict:
        return plant.motion_outputs(state.y, self.params.cables.robot.n,
                                    [t[0] for t in tensions(state, self.params.cables)])

    def pack(self, state) -> list[float]:
        return flatten(state)

    def unpack(self, saved) -> CableState:
        return unflatten(saved, self.params.cables.nodes, self.params.cables.robot.n)
