"""Tension distribution, tension margin and their linear algebra, against numpy and scipy."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linprog, minimize

from components.physics import geometry, linalg, params, tension

INF = math.inf
PAPER4_EXIT_POINTS = tuple(params.DEFAULT_EXIT_POINTS) + ((2.0, 2.0, 3.5),)
T_MIN, T_MAX = 5.0, 500.0
#: Poses of paper4 [m]: the helix start (closed form feasible, minimum norm inside the bounds),
#: one where only the improved closed form is feasible, one where the minimum norm is on a bound.
POSES = {"helix_start": (1.0, -1.0, 0.25), "icf_only": (1.425, -1.425, 0.25),
         "qp_on_bound": (1.425, 1.425, 1.5)}
METHODS = tuple(tension.DISTRIBUTION_METHODS)


def paper4(x, mass=params.DEFAULT_MASS):
    """(W, w) of paper4 at rest at x, built here with numpy."""
    b, x = np.array(PAPER4_EXIT_POINTS), np.asarray(x, float)
    d = b - x
    W = (d / np.linalg.norm(d, axis=1)[:, None]).T
    return W, np.array([0.0, 0.0, mass * params.DEFAULT_GRAVITY])


def scipy_margin(W, w, lo, hi):
    """max s s.t. W t = w, t - s >= lo, t + s <= hi (finite hi), by scipy's HiGHS."""
    m, n = W.shape
    lo, hi = np.broadcast_to(lo, n).astype(float), np.broadcast_to(hi, n).astype(float)
    c = np.zeros(n + 1)
    c[-1] = -1.0
    a_ub = [np.r_[-np.eye(n)[i], 1.0] for i in range(n)]
    b_ub = list(-lo)
    for i in np.flatnonzero(np.isfinite(hi)):
        a_ub.append(np.r_[np.eye(n)[i], 1.0])
        b_ub.append(hi[i])
    res = linprog(c, A_ub=np.array(a_ub), b_ub=b_ub, A_eq=np.c_[W, np.zeros(m)], b_eq=w,
                  bounds=[(None, None)] * (n + 1), method="highs")
    return res


def scipy_nearest(W, w, lo, hi, target):
    """min ||t - target||^2 s.t. W t = w, lo <= t <= hi, by SLSQP with tight tolerances."""
    n = W.shape[1]
    lo, hi = np.broadcast_to(lo, n).astype(float), np.broadcast_to(hi, n).astype(float)
    start = scipy_margin(W, w, lo, hi).x[:n]  # feasible when the margin is >= 0
    k = 1e-4  # scaled objective: SLSQP's ftol is absolute
    res = minimize(lambda t: k * np.sum((t - target) ** 2), start, jac=lambda t: 2 * k * (t - target),
                   method="SLSQP", bounds=[(a, b if np.isfinite(b) else None) for a, b in zip(lo, hi)],
                   constraints=[{"type": "eq", "fun": lambda t: W @ t - w, "jac": lambda t: W}],
                   options={"ftol": 1e-14, "maxiter": 500})
    assert res.success, res.message
    return res.x


def null_line_nearest(W, w, lo, hi, target):
    """The same QP for N = m + 1 exactly: on the line t = t_p + alpha v, clip alpha."""
    t_p = np.linalg.pinv(W) @ w
    v = np.linalg.svd(W)[2][-1]
    alpha = -(t_p - target) @ v / (v @ v)
    with np.errstate(divide="ignore"):
        a1, a2 = (lo - t_p) / v, (hi - t_p) / v
    low, high = np.max(np.minimum(a1, a2)), np.min(np.maximum(a1, a2))
    assert low <= high
    return t_p + np.clip(alpha, low, high) * v


def assert_kkt(W, w, lo, hi, t, target, tol=1e-7):
    """t is feasible and t - target + W^T lam - mu_lo + mu_hi = 0 with mu >= 0 on active bounds."""
    n = W.shape[1]
    lo, hi = np.broadcast_to(lo, n), np.broadcast_to(hi, n)
    np.testing.assert_allclose(W @ t, w, atol=1e-8)
    assert np.all(t >= lo - 1e-8) and np.all(t <= hi + 1e-8)
    at_lo, at_hi = np.flatnonzero(t - lo < 1e-7), np.flatnonzero(hi - t < 1e-7)
    eye = np.eye(n)
    a = np.c_[W.T, -eye[:, at_lo], eye[:, at_hi]]
    coef, *_ = np.linalg.lstsq(a, -(t - target), rcond=None)
    np.testing.assert_allclose(a @ coef, -(t - target), atol=tol * (1 + np.abs(t).max()))
    mu = coef[W.shape[0]:]
    assert np.all(mu >= -tol * (1 + np.abs(t).max())), mu


# --- linear algebra against numpy ---------------------------------------------------------
def test_solve_and_factorisations_match_numpy():
    rng = np.random.default_rng(1)
    for n in (1, 3, 6):
        a, b = rng.normal(size=(n, n)), rng.normal(size=n)
        np.testing.assert_allclose(linalg.solve(a.tolist(), b.tolist()), np.linalg.solve(a, b),
                                   rtol=1e-10, atol=1e-12)
        spd = a @ a.T + n * np.eye(n)
        np.testing.assert_allclose(linalg.cholesky(spd.tolist()), np.linalg.cholesky(spd),
                                   rtol=1e-12, atol=1e-12)
        low = linalg.cholesky(spd.tolist())
        np.testing.assert_allclose(linalg.cholesky_solve(low, b.tolist()), np.linalg.solve(spd, b),
                                   rtol=1e-10)
    perm = np.array([[0.0, 1.0], [1.0, 0.0]])  # needs the row exchange
    np.testing.assert_allclose(linalg.solve(perm.tolist(), [2.0, 3.0]), [3.0, 2.0])


@pytest.mark.parametrize("m,n", [(3, 3), (3, 4), (3, 8), (6, 8)])
def test_pseudo_inverse_and_min_norm_solution_match_numpy(m, n):
    rng = np.random.default_rng(m * 10 + n)
    a, b = rng.normal(size=(m, n)), rng.normal(size=m)
    np.testing.assert_allclose(linalg.pseudo_inverse(a.tolist()), np.linalg.pinv(a), atol=1e-10)
    np.testing.assert_allclose(linalg.min_norm_solution(a.tolist(), b.tolist()),
                               np.linalg.pinv(a) @ b, atol=1e-10)


def test_nearest_solution_matches_numpy_for_rank_deficient_matrices():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(2, 5))
    a = np.r_[a, [a[0] + 2 * a[1]]]  # rank 2
    r = rng.normal(size=5)
    b = a @ rng.normal(size=5)  # consistent
    y, residual = linalg.nearest_solution(a.tolist(), b.tolist(), r.tolist())
    np.testing.assert_allclose(y, r + np.linalg.pinv(a) @ (b - a @ r), atol=1e-10)
    assert residual < 1e-10
    basis, coeff, pivots = linalg.row_space_basis(a.tolist())
    assert len(basis) == 2 == np.linalg.matrix_rank(a) and pivots == [0, 1]
    np.testing.assert_allclose(np.array(basis) @ np.array(basis).T, np.eye(2), atol=1e-14)
    np.testing.assert_allclose(np.array(coeff) @ np.array(basis), a, atol=1e-12)
    _, residual = linalg.nearest_solution(a.tolist(), (b + [0, 0, 1.0]).tolist(), r.tolist())
    assert residual > 0.1  # inconsistent: reported, not hidden


def test_singular_matrices_raise():
    with pytest.raises(linalg.SingularMatrixError):
        linalg.solve([[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0])
    with pytest.raises(linalg.SingularMatrixError):
        linalg.min_norm_solution([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="row 2 has 1 elements"):
        linalg.shape([[1.0, 2.0], [1.0]])


@pytest.mark.parametrize("seed", range(6))
def test_simplex_matches_linprog(seed):
    rng = np.random.default_rng(seed)
    m, n = 3 + seed % 3, 7 + seed
    a = rng.normal(size=(m, n))
    b = a @ rng.uniform(0.1, 2.0, size=n)  # feasible
    c = rng.uniform(0.1, 1.0, size=n)  # c > 0 on x >= 0: bounded
    ref = linprog(c, A_eq=a, b_eq=b, bounds=[(0, None)] * n, method="highs")
    lp = linalg.simplex(c.tolist(), a.tolist(), b.tolist())
    assert lp.status == "optimal"
    assert lp.objective == pytest.approx(ref.fun, rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(a @ lp.x, b, atol=1e-9)
    assert min(lp.x) >= 0.0


def test_simplex_reports_infeasible_and_unbounded_programs():
    # x1 + x2 = -1 with x >= 0: infeasible
    assert linalg.simplex([1.0, 1.0], [[1.0, 1.0]], [-1.0]).status == "infeasible"
    # min -x1 s.t. x1 - x2 = 1: unbounded along (1, 1)
    lp = linalg.simplex([-1.0, 0.0], [[1.0, -1.0]], [1.0])
    assert lp.status == "unbounded"
    np.testing.assert_allclose(np.array([[1.0, -1.0]]) @ lp.ray, [0.0], atol=1e-15)
    assert min(lp.ray) >= 0.0 and np.dot([-1.0, 0.0], lp.ray) < 0.0
    # a redundant row (twice the same constraint) is dropped after phase 1
    lp = linalg.simplex([1.0, 2.0], [[1.0, 1.0], [2.0, 2.0]], [1.0, 2.0])
    assert lp.status == "optimal" and lp.x == pytest.approx([1.0, 0.0])


# --- structure matrix and wrench ----------------------------------------------------------
def test_structure_matrix_columns_are_the_unit_vectors_towards_the_exit_points():
    x = (0.3, -0.4, 1.2)
    W = np.array(tension.structure_matrix(PAPER4_EXIT_POINTS, x))
    assert W.shape == (3, 4)
    np.testing.assert_allclose(W, paper4(x)[0], atol=1e-15)
    _, units = geometry.cable_vectors(x, params.DEFAULT_EXIT_POINTS)
    np.testing.assert_allclose(W[:, :3], np.array(units).T, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(W, axis=0), 1.0, atol=1e-15)


def test_structure_matrix_and_wrench_reject_bad_input():
    with pytest.raises(ValueError, match="exit point b_2 must have 3 elements"):
        tension.structure_matrix([(0, 0, 1), (0, 1)], (0, 0, 0))
    with pytest.raises(ValueError, match="end-effector position x .* must be finite"):
        tension.structure_matrix(PAPER4_EXIT_POINTS, (0, math.nan, 0))
    with pytest.raises(geometry.GeometryError, match="coincides with exit point b_4"):
        tension.structure_matrix(PAPER4_EXIT_POINTS, (2.0, 2.0, 3.5))
    with pytest.raises(ValueError, match="mass = -1"):
        tension.required_wrench(-1.0)


def test_required_wrench_is_m_times_a_minus_g_minus_f_ext():
    assert tension.required_wrench(20.0) == pytest.approx([0.0, 0.0, 20.0 * 9.81])
    w = tension.required_wrench(2.0, (1.0, -2.0, 3.0), (0.0, 0.0, -9.0), (0.5, 0.5, 0.5))
    assert w == pytest.approx([2.0 - 0.5, -4.0 - 0.5, 24.0 - 0.5])


def test_mid_range_tensions_use_the_reference_tension_without_upper_bound():
    assert tension.mid_range_tensions([5.0, 10.0], [500.0, INF], 40.0) == [252.5, 50.0]
    with pytest.raises(ValueError, match="reference_tension"):
        tension.mid_range_tensions([5.0], [INF], -1.0)


def test_the_registry_lists_the_three_methods():
    assert METHODS == ("cf", "icf", "qp")
    for name, entry in tension.DISTRIBUTION_METHODS.items():
        assert entry.name == name and entry.description
    with pytest.raises(ValueError, match="method = 'lp' is unknown: allowed cf, icf, qp"):
        tension.distribute_tensions("lp", *paper4(POSES["helix_start"]), T_MIN, T_MAX)


# --- the methods at three poses of paper4, against scipy --------------------------------
@pytest.mark.parametrize("pose", POSES)
def test_minimum_norm_matches_scipy_and_kkt(pose):
    W, w = paper4(POSES[pose])
    sol = tension.distribute_tensions("qp", W.tolist(), w.tolist(), T_MIN, T_MAX)
    assert sol.feasible and sol.method == "qp" and sol.message == ""
    t = np.array(sol.tensions)
    np.testing.assert_allclose(t, null_line_nearest(W, w, T_MIN, T_MAX, 0.0), atol=1e-9)
    np.testing.assert_allclose(t, scipy_nearest(W, w, T_MIN, T_MAX, np.zeros(4)), atol=1e-5)
    assert_kkt(W, w, T_MIN, T_MAX, t, 0.0)
    if pose == "qp_on_bound":
        assert np.isclose(t, T_MIN, atol=1e-9).sum() == 1


@pytest.mark.parametrize("pose", POSES)
def test_tension_margin_matches_linprog(pose):
    W, w = paper4(POSES[pose])
    ref = scipy_margin(W, w, T_MIN, T_MAX)
    result = tension.tension_margin(W.tolist(), w.tolist(), T_MIN, T_MAX)
    assert result.margin == pytest.approx(-ref.fun, abs=1e-8) and result.message == ""
    t = np.array(result.tensions)
    np.testing.assert_allclose(W @ t, w, atol=1e-8)
    assert min(t - T_MIN).round(8) >= round(result.margin, 8) <= min(T_MAX - t).round(8)
    assert result.margin > 0.0  # the three poses are inside the workspace


@pytest.mark.parametrize("pose", POSES)
def test_closed_forms_against_scipy_qp_of_the_distance_to_mid_range(pose):
    W, w = paper4(POSES[pose])
    t_m = np.full(4, 0.5 * (T_MIN + T_MAX))
    nearest = scipy_nearest(W, w, T_MIN, T_MAX, t_m)
    cf = tension.closed_form(W.tolist(), w.tolist(), T_MIN, T_MAX)
    icf = tension.improved_closed_form(W.tolist(), w.tolist(), T_MIN, T_MAX)
    np.testing.assert_allclose(cf.tensions, t_m + np.linalg.pinv(W) @ (w - W @ t_m), atol=1e-10)
    assert icf.feasible
    np.testing.assert_allclose(W @ np.array(icf.tensions), w, atol=1e-9)
    if cf.feasible:  # Pott's closed form is then the QP of the distance to mid range
        np.testing.assert_allclose(icf.tensions, cf.tensions, atol=1e-12)
        np.testing.assert_allclose(icf.tensions, nearest, atol=1e-5)
        np.testing.assert_allclose(tension.nearest_bounded_tensions(
            W.tolist(), w.tolist(), T_MIN, T_MAX, t_m.tolist()).tensions, nearest, atol=1e-5)
    else:  # a cable fixed at a bound: feasible, and no nearer to t_m than the QP
        assert pose == "icf_only" and icf.iterations == 2 and "t_min" in cf.message
        assert np.isclose(icf.tensions, T_MIN).sum() + np.isclose(icf.tensions, T_MAX).sum() == 1
        assert np.linalg.norm(np.array(icf.tensions) - t_m) >= np.linalg.norm(nearest - t_m) - 1e-6


@pytest.mark.parametrize("pose", POSES)
def test_permuting_the_cables_permutes_the_tensions(pose):
    W, w = paper4(POSES[pose])
    lo, hi = np.array([5.0, 6.0, 7.0, 8.0]), np.array([500.0, 450.0, 480.0, INF])
    base = {k: tension.distribute_tensions(k, W.tolist(), w.tolist(), lo.tolist(), hi.tolist())
            for k in METHODS}
    margin = tension.tension_margin(W.tolist(), w.tolist(), lo.tolist(), hi.tolist()).margin
    for perm in itertools.permutations(range(4)):
        p = list(perm)
        args = (W[:, p].tolist(), w.tolist(), lo[p].tolist(), hi[p].tolist())
        for k in METHODS:
            sol = tension.distribute_tensions(k, *args)
            assert sol.feasible == base[k].feasible
            np.testing.assert_allclose(sol.tensions, np.array(base[k].tensions)[p], atol=1e-9)
        assert tension.tension_margin(*args).margin == pytest.approx(margin, abs=1e-9)


@pytest.mark.parametrize("t_max", [T_MAX, INF])
def test_three_cables_give_the_unique_solution(t_max):
    x = (0.4, -0.7, 1.1)
    W, w = paper4(x)
    W3 = W[:, :3]
    exact = np.linalg.solve(W3, w)
    for k in METHODS:
        sol = tension.distribute_tensions(k, W3.tolist(), w.tolist(), T_MIN, t_max)
        assert sol.feasible, sol
        np.testing.assert_allclose(sol.tensions, exact, rtol=1e-12)
    margin = tension.tension_margin(W3.tolist(), w.tolist(), T_MIN, t_max).margin
    expected = min(exact - T_MIN) if t_max == INF else min(min(exact - T_MIN), min(t_max - exact))
    assert margin == pytest.approx(expected, abs=1e-9)


# --- larger robots: more active-set iterations --------------------------------------------
@pytest.mark.parametrize("seed", range(5))
def test_redundant_random_robots_match_scipy(seed):
    rng = np.random.default_rng(100 + seed)
    n = 5 + seed
    angles = np.sort(rng.uniform(0, 2 * np.pi, n))
    b = np.c_[2.0 * np.cos(angles), 2.0 * np.sin(angles), rng.uniform(2.5, 3.5, n)]
    x = np.r_[rng.uniform(-0.5, 0.5, 2), 0.5]
    W = np.array(tension.structure_matrix(b.tolist(), x.tolist()))
    w = np.array(tension.required_wrench(50.0, rng.normal(size=3)))
    lo = rng.uniform(0.0, 30.0, n)
    hi = np.where(rng.uniform(size=n) < 0.3, INF, rng.uniform(150.0, 400.0, n))
    target = rng.uniform(-50, 300, n)  # pulls some cables onto their bounds
    ref = scipy_margin(W, w, lo, hi)
    result = tension.tension_margin(W.tolist(), w.tolist(), lo.tolist(), hi.tolist())
    assert result.margin == pytest.approx(-ref.fun, abs=1e-7)
    if result.margin < 0:
        pytest.skip("pose outside the random robot's workspace")
    for goal in (np.zeros(n), target):
        sol = tension.nearest_bounded_tensions(W.tolist(), w.tolist(), lo.tolist(), hi.tolist(),
                                               goal.tolist())
        assert sol.feasible and sol.message == ""
        assert_kkt(W, w, lo, hi, np.array(sol.tensions), goal)
        np.testing.assert_allclose(sol.tensions, scipy_nearest(W, w, lo, hi, goal), atol=1e-4)
    icf = tension.improved_closed_form(W.tolist(), w.tolist(), lo.tolist(), hi.tolist())
    if icf.feasible:
        np.testing.assert_allclose(W @ np.array(icf.tensions), w, atol=1e-8)
        assert np.all(np.array(icf.tensions) >= lo - 1e-8) and np.all(np.array(icf.tensions) <= hi + 1e-8)


# --- infeasible and unbounded cases -------------------------------------------------------
@pytest.mark.parametrize("case", ["pushes_down", "outside_workspace"])
def test_every_method_flags_an_infeasible_wrench(case):
    if case == "pushes_down":  # a suspended robot cannot pull its platform down harder than gravity
        W, _ = paper4(POSES["helix_start"])
        w = np.array([0.0, 0.0, -50.0])
    else:
        W, w = paper4((-1.425, 0.0, 1.5))
    ref = scipy_margin(W, w, T_MIN, T_MAX)
    result = tension.tension_margin(W.tolist(), w.tolist(), T_MIN, T_MAX)
    assert result.margin == pytest.approx(-ref.fun, abs=1e-8) and result.margin < 0
    for k in METHODS:
        sol = tension.distribute_tensions(k, W.tolist(), w.tolist(), T_MIN, T_MAX)
        assert not sol.feasible and sol.message, sol
        assert all(math.isfinite(v) for v in sol.tensions)
        np.testing.assert_allclose(W @ np.array(sol.tensions), w, atol=1e-8)  # W t = w, bounds off
    assert "tension margin" in tension.minimum_norm(W.tolist(), w.tolist(), T_MIN, T_MAX).message


def test_a_wrench_outside_the_span_of_the_cables_is_flagged():
    W = [[1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0], [1.0, -1.0, 2.0, 0.5]]  # rank 2
    w = [1.0, 1.0, 0.0]
    assert tension.tension_margin(W, w, 0.0, 10.0).margin == -INF
    for k in METHODS:
        sol = tension.distribute_tensions(k, W, w, 0.0, 10.0)
        assert not sol.feasible and "span" in sol.message, sol


def test_the_margin_is_infinite_when_the_cables_can_pull_against_each_other_forever():
    x = np.zeros(3)
    b = [(1.0, 1.0, 1.0), (1.0, -1.0, -1.0), (-1.0, 1.0, -1.0), (-1.0, -1.0, 1.0)]  # tetrahedron
    W = tension.structure_matrix(b, x)
    w = tension.required_wrench(20.0)
    result = tension.tension_margin(W, w, 1.0, INF)
    assert result.margin == INF and result.message == ""
    t = np.array(result.tensions)
    np.testing.assert_allclose(np.array(W) @ t, w, atol=1e-9)
    assert np.all(t >= 1.0 - 1e-9)
    assert scipy_margin(np.array(W), np.array(w), 1.0, INF).status == 3  # linprog: unbounded
    sol = tension.minimum_norm(W, w, 1.0, INF)
    assert sol.feasible
    assert_kkt(np.array(W), np.array(w), 1.0, INF, np.array(sol.tensions), 0.0)
    # with upper bounds the margin is finite again
    assert tension.tension_margin(W, w, 1.0, 100.0).margin == pytest.approx(
        -scipy_margin(np.array(W), np.array(w), 1.0, 100.0).fun, abs=1e-8)


def test_the_active_set_iteration_limit_is_reported():
    W, w = paper4(POSES["qp_on_bound"])
    sol = tension.minimum_norm(W.tolist(), w.tolist(), T_MIN, T_MAX, max_iterations=1)
    assert sol.feasible and "iteration limit 1" in sol.message
    np.testing.assert_allclose(W @ np.array(sol.tensions), w, atol=1e-8)


@pytest.mark.parametrize("args,match", [
    (([[1.0, 0.0]], [1.0, 2.0], 0.0, 1.0), "wrench w must have 1 elements"),
    (([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], [1.0, 1.0, 1.0], 0.0, 1.0), "at least as many cables"),
    (([[1.0, 0.0, 1.0]], [1.0], [0.0, 0.0], 1.0), "t_min must have one value per cable"),
    (([[1.0, 0.0, 1.0]], [1.0], 0.0, [1.0, 0.5, -1.0]), r"cable 3: t_min = 0.0 N > t_max = -1.0"),
    (([[1.0, 0.0, 1.0]], [1.0], math.nan, 1.0), r"t_min\[1\] = nan"),
    (([[1.0, math.inf, 1.0]], [1.0], 0.0, 1.0), "structure matrix W must be finite"),
    (([[1.0, 0.0], [1.0]], [1.0, 1.0], 0.0, 1.0), "W is malformed: matrix row 2"),
])
def test_malformed_problems_raise_value_error_for_every_method(args, match):
    for function in [e.function for e in tension.DISTRIBUTION_METHODS.values()] + [
            tension.tension_margin]:
        with pytest.raises(ValueError, match=match):
            function(*args)
