"""The tension margin along a path, against independent solutions: numpy's solve for the
non-redundant paper robot (margin = the smallest of its unique tensions when t_min = 0, t_max =
inf) and scipy's linear program for the redundant paper4 robot."""
import math

import numpy as np
import pytest
from scipy.optimize import linprog

from orchestrator.cdpr.path_margin import path_margin

PAPER = [(2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5)]
PAPER4 = PAPER + [(2.0, 2.0, 3.5)]
G, M = 9.81, 20.0


def helix(n=301, radius=0.5, centre=(0.5, -1.0, 0.25), omega=2.0):
    """A circle in time: positions and exact accelerations."""
    t = np.linspace(0.0, 3.0, n)
    x = np.stack([centre[0] + radius * np.cos(omega * t), centre[1] + radius * np.sin(omega * t),
                  np.full(n, centre[2]) + 0.05 * t], axis=1)
    a = np.stack([-radius * omega ** 2 * np.cos(omega * t), -radius * omega ** 2 * np.sin(omega * t),
                  np.zeros(n)], axis=1)
    return t, x, a


def structure(b, x):
    d = np.asarray(b) - np.asarray(x)
    return (d / np.linalg.norm(d, axis=1)[:, None]).T


def lp_margin(b, x, w, lo, hi):
    """max s: W t = w, lo + s <= t <= hi - s (scipy HiGHS); variables (t, s)."""
    n = len(b)
    W = structure(b, x)
    a_eq = np.hstack([W, np.zeros((3, 1))])
    rows, rhs = [], []
    for i in range(n):
        row = np.zeros(n + 1); row[i] = -1.0; row[n] = 1.0; rows.append(row); rhs.append(-lo[i])
        if math.isfinite(hi[i]):
            row = np.zeros(n + 1); row[i] = 1.0; row[n] = 1.0; rows.append(row); rhs.append(hi[i])
    res = linprog(np.r_[np.zeros(n), -1.0], A_ub=np.array(rows), b_ub=rhs, A_eq=a_eq, b_eq=w,
                  bounds=[(None, None)] * (n + 1), method="highs")
    assert res.status == 0, res.message
    return -res.fun


def test_paper_robot_margin_is_the_smallest_unique_tension():
    t, x, a = helix()
    result = path_margin(PAPER, M, G, [0.0] * 3, [math.inf] * 3, t, x, a, every=1)
    expected = [min(np.linalg.solve(structure(PAPER, xk), M * (ak + [0, 0, G])))
                for xk, ak in zip(x, a)]
    k = int(np.argmin(expected))
    assert result.smallest == pytest.approx(expected[k], rel=1e-9)
    assert result.time == t[k] and result.evaluated == len(t) and result.outside == ()
    assert result.warning() is None


def test_redundant_robot_margin_matches_scipy_at_every_evaluated_instant():
    t, x, a = helix(n=61)
    lo, hi = [5.0] * 4, [500.0] * 4
    result = path_margin(PAPER4, M, G, lo, hi, t, x, a, every=7)
    indices = list(range(0, 61, 7)) + [60]
    expected = [lp_margin(PAPER4, x[k], M * (a[k] + [0, 0, G]), lo, hi) for k in indices]
    assert result.evaluated == len(indices)
    assert result.smallest == pytest.approx(min(expected), rel=1e-7)


def test_a_path_outside_the_workspace_is_found_and_warned_about():
    # Bounds that only a slow platform meets: the circle's accelerations leave them behind.
    t, x, a = helix(n=101, omega=6.0)
    hi = 200.0
    result = path_margin(PAPER4, M, G, [5.0] * 4, [hi] * 4, t, x, a, every=1)
    margins = [lp_margin(PAPER4, xk, M * (ak + [0, 0, G]), [5.0] * 4, [hi] * 4)
               for xk, ak in zip(x, a)]
    negative = [tk for tk, m in zip(t, margins) if m < 0]
    assert negative, "the test path must leave the workspace"
    assert result.outside and result.outside[0][0] == negative[0]
    assert sum(1 for tk in t if any(lo <= tk <= hi_ for lo, hi_ in result.outside)) == len(negative)
    assert "leaves the wrench-feasible workspace" in result.warning()
