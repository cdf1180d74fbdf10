"""Cable geometry of a point-mass CDPR: lengths, unit vectors, wrench matrix."""
from __future__ import annotations

import numpy as np


class GeometryError(ValueError):
    """The end-effector position is outside the region where the model holds."""


def cable_vectors(x: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cable lengths and unit vectors from the EE towards each exit point.

    Parameters
    ----------
    x : ndarray, shape (3,)
        End-effector position [m].
    b : ndarray, shape (3, 3)
        Exit points [m], one row per cable.

    Returns
    -------
    lengths : ndarray, shape (3,)
        Geometric (stretched) cable lengths L_i = ||b_i - x|| [m].
    units : ndarray, shape (3, 3)
        Row i is u_i = (b_i - x) / L_i.
    """
    diff = b - x
    lengths = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    return lengths, diff / lengths[:, None]


def length_rates(units: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rates of the geometric cable lengths dL_i/dt = -u_i . v [m/s]."""
    return -units @ v


def trilaterate(b: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Point at distances ``lengths`` from the three exit points, on the lower side.

    Parameters
    ----------
    b : ndarray, shape (3, 3)
        Exit points [m], one row per cable.
    lengths : ndarray, shape (3,)
        Distances [m].

    Returns
    -------
    ndarray, shape (3,)
        The intersection of the three spheres with the smaller z.

    Raises
    ------
    GeometryError
        If the spheres do not intersect (cables too short for any common point).
    """
    ex = b[1] - b[0]
    d = np.linalg.norm(ex)
    ex = ex / d
    i = ex @ (b[2] - b[0])
    ey = b[2] - b[0] - i * ex
    ey = ey / np.linalg.norm(ey)
    ez = np.cross(ex, ey)
    j = ey @ (b[2] - b[0])
    r1, r2, r3 = lengths
    px = (r1 ** 2 - r2 ** 2 + d ** 2) / (2 * d)
    py = (r1 ** 2 - r3 ** 2 + i ** 2 + j ** 2) / (2 * j) - i * px / j
    pz2 = r1 ** 2 - px ** 2 - py ** 2
    if pz2 < 0.0:
        raise GeometryError(f"cable lengths {lengths.tolist()} m are too short to meet at a point")
    base = b[0] + px * ex + py * ey
    candidates = (base + np.sqrt(pz2) * ez, base - np.sqrt(pz2) * ez)
    return min(candidates, key=lambda p: p[2])

