"""Cable geometry of a point-mass CDPR on N cables, and the 3-vector algebra it needs, on plain
floats.

Vectors are sequences of three floats (tuples here); matrices are three rows; per-cable data
are sequences of N rows.
"""
from __future__ import annotations

import math


class GeometryError(ValueError):
    """The end-effector position is outside the region where the model holds."""


def sub(a, b) -> tuple[float, float, float]:
    """a - b."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def dot(a, b) -> float:
    """a . b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b) -> tuple[float, float, float]:
    """a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a) -> float:
    """Euclidean norm of a."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def solve3(rows, rhs) -> tuple[float, float, float]:
    """Solve A y = rhs for a 3x3 matrix A given by its rows (Cramer's rule).

    Raises
    ------
    ZeroDivisionError
        If A is exactly singular.
    """
    r0, r1, r2 = rows
    c0, c1, c2 = cross(r1, r2), cross(r2, r0), cross(r0, r1)  # columns of adj(A)^T
    det = dot(r0, c0)
    # A^-1 = [c0 c1 c2] / det, so y = (c0 rhs_0 + c1 rhs_1 + c2 rhs_2) / det.
    return tuple((c0[k] * rhs[0] + c1[k] * rhs[1] + c2[k] * rhs[2]) / det for k in range(3))


def cable_vectors(x, b) -> tuple[list[float], list[tuple[float, float, float]]]:
    """Cable lengths and unit vectors from the EE towards each exit point.

    The one kernel of the cable geometry: the plant's cable forces (paper eq. 7), the rigid
    inverse dynamics (eq. 2) and the open-loop elasto-dynamic model all use it.

    Parameters
    ----------
    x : sequence of 3 floats
        End-effector position [m].
    b : N sequences of 3 floats
        Exit points [m], one row per cable.

    Returns
    -------
    lengths : list of N floats
        Geometric (stretched) cable lengths L_i = ||b_i - x|| [m].
    units : list of N tuples
        Row i is u_i = (b_i - x) / L_i.
    """
    x0, x1, x2 = x[0], x[1], x[2]
    sqrt = math.sqrt
    lengths, units = [], []
    for b0, b1, b2 in b:  # the hottest kernel: no helper calls
        d0, d1, d2 = b0 - x0, b1 - x1, b2 - x2
        L = sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        lengths.append(L)
        units.append((d0 / L, d1 / L, d2 / L))
    return lengths, units


def length_rates(units, v) -> list[float]:
    """Rates of the geometric cable lengths dL_i/dt = -u_i . v [m/s]."""
    v0, v1, v2 = v[0], v[1], v[2]
    return [-(u[0] * v0 + u[1] * v1 + u[2] * v2) for u in units]


def length_accels(lengths, units, v, a) -> tuple[float, float, float]:
    """Second derivatives of the geometric cable lengths [m/s^2].

    Differentiating dL_i/dt = -u_i . v with du_i/dt = -(v - u_i (u_i . v)) / L_i gives
    d2L_i/dt2 = (v . v - (u_i . v)^2) / L_i - u_i . a.

    Parameters
    ----------
    lengths, units : from :func:`cable_vectors` at the EE position
        Cable lengths [m] and unit vectors towards the exit points.
    v, a : sequence of 3 floats
        EE velocity [m/s] and acceleration [m/s^2].
    """
    vv = dot(v, v)
    out = []
    for L, u in zip(lengths, units):
        uv = dot(u, v)
        out.append((vv - uv * uv) / L - dot(u, a))
    return tuple(out)


def trilaterate(b, lengths) -> tuple[float, float, float]:
    """Point at distances ``lengths`` from the three exit points, on the lower side.

    Parameters
    ----------
    b : 3 sequences of 3 floats
        Exit points [m], one row per cable.
    lengths : sequence of 3 floats
        Distances [m].

    (With N > 3 cables, pass three exit points that span a triangle and their lengths.)

    Returns
    -------
    tuple of 3 floats
        The intersection of the three spheres with the smaller z.

    Raises
    ------
    GeometryError
        If the spheres do not intersect (cables too short for any common point).
    """
    b0, b1, b2 = b
    ex = sub(b1, b0)
    d = norm(ex)
    ex = tuple(c / d for c in ex)
    b20 = sub(b2, b0)
    i = dot(ex, b20)
    ey = tuple(c - i * e for c, e in zip(b20, ex))
    n_ey = norm(ey)
    ey = tuple(c / n_ey for c in ey)
    ez = cross(ex, ey)
    j = dot(ey, b20)
    r1, r2, r3 = (float(v) for v in lengths)
    px = (r1 ** 2 - r2 ** 2 + d ** 2) / (2 * d)
    py = (r1 ** 2 - r3 ** 2 + i ** 2 + j ** 2) / (2 * j) - i * px / j
    pz2 = r1 ** 2 - px ** 2 - py ** 2
    if pz2 < 0.0:
        raise GeometryError(f"cable lengths {[r1, r2, r3]} m are too short to meet at a point")
    base = tuple(b0[k] + px * ex[k] + py * ey[k] for k in range(3))
    pz = math.sqrt(pz2)
    candidates = (tuple(base[k] + pz * ez[k] for k in range(3)),
                  tuple(base[k] - pz * ez[k] for k in range(3)))
    return min(candidates, key=lambda p: p[2])
