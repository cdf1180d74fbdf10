"""Cable tensions of a redundant CDPR: structure matrix, tension distribution, tension margin.

A robot with N cables and m degrees of freedom (m = 3 for a point-mass platform, 6 for a rigid
body) holds its platform in equilibrium with tensions t (N values, [N]) when

    W t = w,        t_min <= t <= t_max,                                          (T1)

where W (m x N) is the structure matrix and w the wrench the cables must exert. For N = m,
W is square and t = W^-1 w is the only candidate; for N > m the cables are redundant and
(T1) has an (N - m)-dimensional family of solutions, from which a *tension distribution*
picks one (Pott, *Cable-Driven Parallel Robots*, Springer 2018, ch. 3):

- ``cf``  the closed form (Pott, Bruckmann, Mikelsons, "Closed-form force distribution for
  parallel wire robots", Computational Kinematics 2009): t = t_m + W^+ (w - W t_m) with the
  mid-range tensions t_m (:func:`mid_range_tensions`), i.e. the solution of W t = w nearest to
  t_m; feasible only when it lands inside the bounds;
- ``icf`` the improved closed form (Pott, "An improved force distribution algorithm for
  over-constrained cable-driven parallel robots", Computational Kinematics 2013, Springer 2014,
  pp. 139-146): while the closed form violates a bound, fix the cable with the largest violation
  at that bound, move its force to the right-hand side and redo the closed form with the
  remaining cables; infeasible once fewer than m cables remain free;
- ``qp``  the bounded minimum-norm tensions, min ||t||^2 subject to (T1), by a primal
  active-set method started from the tensions of the margin LP.

Every method returns a :class:`TensionSolution` and never raises for an infeasible wrench
(``feasible`` is False and ``message`` says why); malformed input raises ValueError.

The *tension margin* (:func:`tension_margin`) is the largest s for which some t with W t = w
keeps every t_i at least s inside its bounds, t_min + s <= t <= t_max - s (only the lower side
for a cable with t_max = inf), from a linear program with s free in sign: s >= 0 exactly on the
wrench-feasible workspace (Bosscher, Riechel, Ebert-Uphoff, IEEE TRO 22(5), 2006), s < 0 outside
it (then -s is the smallest worst-case bound violation of any solution of W t = w).

Sign convention: column i of W is the unit vector u_i = (b_i - x) / ||b_i - x|| from the
end-effector towards exit point b_i, so W t is the force the cables exert on the platform.
Newton's law m a = W t + m g + f_ext gives the wrench of (T1), w = m (a - g) - f_ext
(:func:`required_wrench`), g the gravity vector, e.g. (0, 0, -9.81) m/s^2. For a rigid body
the column will be [u_i; (R a_i) x u_i] (6 x N), with the platform's attachment points a_i and
orientation R; everything below except :func:`structure_matrix` works for any m <= N.

Standard library only: this runs inside the reference FMU.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

from . import linalg
from .geometry import GeometryError
from .params import DEFAULT_GRAVITY

#: Gravity vector g [m/s^2] of the paper's robot: DEFAULT_GRAVITY along -z.
DEFAULT_GRAVITY_VECTOR = (0.0, 0.0, -DEFAULT_GRAVITY)

#: Offset above t_min [N] of the reference tension of a cable without upper bound (t_max = inf),
#: where the mid range (t_min + t_max) / 2 does not exist (:func:`mid_range_tensions`).
DEFAULT_REFERENCE_TENSION = 100.0

#: Relative feasibility tolerance: a bound counts as kept when violated by at most this times
#: (1 + the largest magnitude among w, t_min and the finite t_max) [N].
FEASIBILITY_TOLERANCE = 1e-9


class TensionSolution(NamedTuple):
    """Tensions from a distribution method.

    Attributes
    ----------
    tensions : tuple of N floats
        Cable tensions t [N]. When infeasible: the method's last candidate (``cf``, ``icf``: a
        solution of W t = w that leaves the bounds; ``qp``: the tensions of the margin LP,
        which violate the bounds least in the worst case), or NaN when W t = w has no solution
        at all (w outside the span of the cable directions).
    feasible : bool
        Whether W t = w and t_min <= t <= t_max hold (to ``FEASIBILITY_TOLERANCE``).
    method : str
        Name of the method in ``DISTRIBUTION_METHODS``.
    iterations : int
        Closed-form evaluations (``cf``, ``icf``) or active-set iterations (``qp``).
    message : str
        Empty when feasible and converged; else why not.
    """

    tensions: tuple
    feasible: bool
    method: str
    iterations: int
    message: str


class TensionMargin(NamedTuple):
    """The tension margin of a wrench (:func:`tension_margin`).

    Attributes
    ----------
    margin : float
        Largest s with t_min + s <= t <= t_max - s for some t with W t = w [N]; negative outside
        the wrench-feasible workspace; +inf when no cable has an upper bound and W has a
        positive null vector (every tension can grow without limit); -inf when W t = w has no
        solution at all.
    tensions : tuple of N floats
        A t that achieves the margin (not unique in general). When the margin is +inf: a
        feasible t (margin >= 0 for it) on the unbounded ray; when -inf: NaN.
    iterations : int
        Simplex pivots.
    message : str
        Empty when the LP was solved; else what went wrong.
    """

    margin: float
    tensions: tuple
    iterations: int
    message: str


#: A model description holds no infinite start value well: an upper tension bound at or above
#: this [N] means "no upper bound" (the reference FMU's t_max[i], and who reads it).
NO_UPPER_BOUND = 1e30


def upper_bound(value: float) -> float:
    """An upper tension bound [N] as the distributions take it: inf from :data:`NO_UPPER_BOUND` on."""
    return math.inf if value >= NO_UPPER_BOUND else float(value)


class DistributionMethod(NamedTuple):
    """An entry of ``DISTRIBUTION_METHODS``: the name, the function, a one-line description."""

    name: str
    function: Callable[..., TensionSolution]
    description: str


#: The tension distributions by name, in the order of the FMU's enumeration and of the CLI's
#: choices: name -> DistributionMethod.
DISTRIBUTION_METHODS: dict[str, DistributionMethod] = {}


def distribution_method(name: str, description: str):
    """Register the decorated function in ``DISTRIBUTION_METHODS`` under ``name``.

    The function takes (W, w, t_min, t_max) and the keywords ``reference_tension`` and
    ``max_iterations``, and returns a :class:`TensionSolution`.
    """
    def register(function):
        if name in DISTRIBUTION_METHODS:
            raise ValueError(f"tension distribution method {name!r} is registered twice")
        DISTRIBUTION_METHODS[name] = DistributionMethod(name, function, description)
        return function
    return register


# --- the structure matrix and the wrench --------------------------------------------------
def structure_matrix(exit_points, x) -> list[list[float]]:
    """Structure matrix W (3 x N) of a point-mass platform at x.

    Column i is u_i = (b_i - x) / ||b_i - x||, the unit vector from the end-effector towards
    exit point b_i, so that W t is the force of the cables on the platform (the transpose of the
    rows of unit vectors of :func:`geometry.cable_vectors`, for any N).

    Parameters
    ----------
    exit_points : N sequences of 3 floats
        Exit points b_i [m], one row per cable.
    x : sequence of 3 floats
        End-effector position [m].

    Returns
    -------
    list of 3 lists of N floats
        The rows of W.

    Raises
    ------
    ValueError
        If a point does not have three finite coordinates, or there is no exit point.
    GeometryError
        If x coincides with an exit point (u_i undefined).
    """
    x = _finite_vector(x, 3, "end-effector position x")
    if len(exit_points) == 0:
        raise ValueError("structure_matrix needs at least one exit point")
    columns = []
    for i, b in enumerate(exit_points):
        b = _finite_vector(b, 3, f"exit point b_{i + 1}")
        d = (b[0] - x[0], b[1] - x[1], b[2] - x[2])
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        if length == 0.0:
            raise GeometryError(f"end-effector position x = {list(x)} m coincides with exit "
                                f"point b_{i + 1}: the cable direction is undefined")
        columns.append((d[0] / length, d[1] / length, d[2] / length))
    return [[col[k] for col in columns] for k in range(3)]


def required_wrench(mass: float, acceleration=(0.0, 0.0, 0.0), gravity=DEFAULT_GRAVITY_VECTOR,
                    external_force=(0.0, 0.0, 0.0)) -> list[float]:
    """Force w = m (a - g) - f_ext [N] that the cables must exert on a point mass.

    From m a = W t + m g + f_ext (the feed-forward's equilibrium, paper eq. 2 for any N).

    Parameters
    ----------
    mass : float
        Platform mass m [kg] (with any payload).
    acceleration : sequence of 3 floats
        Platform acceleration a [m/s^2].
    gravity : sequence of 3 floats
        Gravity vector g [m/s^2], (0, 0, -9.81) for the paper's robot.
    external_force : sequence of 3 floats
        Other external force f_ext on the platform [N].
    """
    a = _finite_vector(acceleration, 3, "acceleration a")
    g = _finite_vector(gravity, 3, "gravity g")
    f = _finite_vector(external_force, 3, "external force f_ext")
    m = float(mass)
    if not math.isfinite(m) or m <= 0.0:
        raise ValueError(f"mass = {mass!r} kg is out of range: must be finite and > 0")
    return [m * (a[k] - g[k]) - f[k] for k in range(3)]


def mid_range_tensions(t_min, t_max, reference_tension: float = DEFAULT_REFERENCE_TENSION):
    """Mid-range tensions t_m [N] of the closed forms.

    t_m,i = (t_min,i + t_max,i) / 2 for a cable with a finite upper bound, and
    t_m,i = t_min,i + ``reference_tension`` for a cable with t_max,i = inf, where the mid range
    does not exist (the closed form then pulls that cable towards a stated working tension).
    """
    ref = float(reference_tension)
    if not math.isfinite(ref) or ref < 0.0:
        raise ValueError(f"reference_tension = {reference_tension!r} N is out of range: "
                         "must be finite and >= 0")
    return [0.5 * (lo + hi) if math.isfinite(hi) else lo + ref for lo, hi in zip(t_min, t_max)]


# --- input checks -------------------------------------------------------------------------
def _finite_vector(value, n, name) -> tuple:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a sequence of {n} numbers, got {value!r}") from None
    if len(out) != n:
        raise ValueError(f"{name} must have {n} elements, got {len(out)}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} = {list(out)} must be finite")
    return out


def _bounds(value, n, name) -> list[float]:
    try:
        return [float(value)] * n
    except TypeError:
        pass
    out = [float(v) for v in value]
    if len(out) != n:
        raise ValueError(f"{name} must have one value per cable ({n}), got {len(out)}")
    return out


def _problem(W, w, t_min, t_max):
    """Checked copies (W rows, w, t_min, t_max, tolerance) of a tension problem (T1)."""
    try:
        m, n = linalg.shape(W)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"structure matrix W is malformed: {exc}") from None
    if m > n:
        raise ValueError(f"structure matrix W is {m} x {n}: needs at least as many cables (N = "
                         f"{n}) as degrees of freedom (m = {m})")
    rows = [[float(v) for v in row] for row in W]
    if not all(math.isfinite(v) for row in rows for v in row):
        raise ValueError("structure matrix W must be finite")
    w = list(_finite_vector(w, m, "wrench w"))
    lo, hi = _bounds(t_min, n, "t_min"), _bounds(t_max, n, "t_max")
    for i, (a, b) in enumerate(zip(lo, hi)):
        if not math.isfinite(a):
            raise ValueError(f"t_min[{i + 1}] = {a!r} N must be finite")
        if math.isnan(b) or b == -math.inf:
            raise ValueError(f"t_max[{i + 1}] = {b!r} N must be a number or +inf")
        if a > b:
            raise ValueError(f"cable {i + 1}: t_min = {a!r} N > t_max = {b!r} N")
    scale = max([abs(v) for v in w] + [abs(v) for v in lo] + [abs(v) for v in hi if math.isfinite(v)])
    return rows, w, lo, hi, FEASIBILITY_TOLERANCE * (1.0 + scale)


def _columns(rows, index):
    """The sub-matrix of the columns ``index`` of W."""
    return [[row[j] for j in index] for row in rows]


def _worst_violation(t, lo, hi, index):
    """(amount, cable, bound, side) of the largest bound violation among cables ``index``."""
    worst = (0.0, None, None, None)
    for j in index:
        if lo[j] - t[j] > worst[0]:
            worst = (lo[j] - t[j], j, lo[j], "t_min")
        if t[j] - hi[j] > worst[0]:
            worst = (t[j] - hi[j], j, hi[j], "t_max")
    return worst


def _describe(amount, j, bound, side):
    return f"cable {j + 1} is {amount:.6g} N beyond its {side} = {bound:.6g} N"


def _nan(n):
    return (math.nan,) * n


def _closed_form_step(rows, w, t_m, index):
    """t_m + W_F^+ (w - W_F t_m) over the free cables ``index`` (None if W_F is rank deficient)."""
    sub = _columns(rows, index)
    rhs = [wi - linalg.dot(r, [t_m[j] for j in index]) for wi, r in zip(w, sub)]
    try:
        step = linalg.min_norm_solution(sub, rhs)
    except linalg.SingularMatrixError:
        return None
    return [t_m[j] + s for j, s in zip(index, step)]


def _rank_deficient(rows, w, n, method, iterations, free):
    """The answer when the structure matrix of the free cables has rank < m."""
    y, residual = linalg.nearest_solution(_columns(rows, free), w, [0.0] * len(free))
    if residual > 1e-9 * (1.0 + max(abs(v) for v in w)):
        return TensionSolution(_nan(n), False, method, iterations,
                               f"the wrench is outside the span of the {len(free)} free cables' "
                               f"directions (W has rank < {len(w)}; residual {residual:.3g} N)")
    return None


# --- the distribution methods -------------------------------------------------------------
@distribution_method("cf", "closed form t_m + W^+ (w - W t_m) (Pott et al. 2009)")
def closed_form(W, w, t_min, t_max, *, reference_tension: float = DEFAULT_REFERENCE_TENSION,
                max_iterations: int | None = None) -> TensionSolution:
    """Plain closed-form tension distribution (Pott, Bruckmann, Mikelsons 2009).

    t = t_m + W^+ (w - W t_m), W^+ = W^T (W W^T)^-1, t_m = :func:`mid_range_tensions`: the
    solution of W t = w nearest to t_m. Feasible when it lies within the bounds.

    Parameters
    ----------
    W : m x N matrix
        Structure matrix (rows), m <= N.
    w : sequence of m floats
        Wrench the cables must exert [N] (:func:`required_wrench`).
    t_min, t_max : float or sequence of N floats
        Tension bounds [N]; t_max may be inf.
    reference_tension : float
        Offset [N] of t_m above t_min for cables without upper bound.
    max_iterations : ignored
        Accepted for a common signature; the closed form has one step.
    """
    rows, w, lo, hi, tol = _problem(W, w, t_min, t_max)
    n = len(lo)
    t_m = mid_range_tensions(lo, hi, reference_tension)
    t = _closed_form_step(rows, w, t_m, list(range(n)))
    if t is None:
        bad = _rank_deficient(rows, w, n, "cf", 1, list(range(n)))
        return bad or TensionSolution(_nan(n), False, "cf", 1,
                                      "the structure matrix is rank deficient (singular pose)")
    amount, j, bound, side = _worst_violation(t, lo, hi, range(n))
    if amount > tol:
        return TensionSolution(tuple(t), False, "cf", 1,
                               "closed form leaves the bounds: " + _describe(amount, j, bound, side))
    return TensionSolution(tuple(t), True, "cf", 1, "")


@distribution_method("icf", "improved closed form: fix violated cables at their bound (Pott 2014)")
def improved_closed_form(W, w, t_min, t_max, *,
                         reference_tension: float = DEFAULT_REFERENCE_TENSION,
                         max_iterations: int | None = None) -> TensionSolution:
    """Pott's improved closed-form tension distribution (CK 2013, Springer 2014).

    Start with every cable free and t from the closed form (:func:`closed_form`). While a free
    cable violates a bound, take the one with the largest violation, fix it at the bound it
    violates, subtract its force from the wrench, w <- w - W_j t_j, and recompute the closed
    form t_F = t_m,F + W_F^+ (w - W_F t_m,F) with the remaining free cables F (their mid-range
    tensions unchanged). Stop when every tension is within its bounds (feasible), or when fixing
    would leave fewer than m free cables or the free cables' matrix W_F loses rank
    (infeasible). Each round fixes one more cable, so at most N - m + 1 closed forms run.

    Parameters
    ----------
    W, w, t_min, t_max, reference_tension
        As for :func:`closed_form`.
    max_iterations : ignored
        The loop ends by itself after at most N - m + 1 rounds.
    """
    rows, w, lo, hi, tol = _problem(W, w, t_min, t_max)
    m, n = len(rows), len(lo)
    t_m = mid_range_tensions(lo, hi, reference_tension)
    free = list(range(n))
    t = list(t_m)
    rhs = list(w)
    iterations = 0
    while True:
        step = _closed_form_step(rows, rhs, t_m, free)
        iterations += 1
        if step is None:
            bad = _rank_deficient(rows, rhs, n, "icf", iterations, free)
            if bad is not None:
                return bad
            return TensionSolution(tuple(t), False, "icf", iterations,
                                   f"the {len(free)} free cables {[j + 1 for j in free]} cannot "
                                   "balance the wrench: their structure matrix is rank deficient")
        for j, v in zip(free, step):
            t[j] = v
        amount, j, bound, side = _worst_violation(t, lo, hi, free)
        if amount <= tol:
            return TensionSolution(tuple(t), True, "icf", iterations, "")
        if len(free) <= m:
            fixed = [k + 1 for k in range(n) if k not in free]
            return TensionSolution(tuple(t), False, "icf", iterations,
                                   f"no feasible tensions: with cables {fixed} fixed at a bound, "
                                   + _describe(amount, j, bound, side)
                                   + f" and only {len(free)} cables (= degrees of freedom) are free")
        free.remove(j)
        t[j] = bound
        rhs = [r - row[j] * bound for r, row in zip(rhs, rows)]


@distribution_method("qp", "bounded minimum-norm tensions min ||t||^2 (primal active set)")
def minimum_norm(W, w, t_min, t_max, *, reference_tension: float = DEFAULT_REFERENCE_TENSION,
                 max_iterations: int | None = None) -> TensionSolution:
    """Bounded minimum-norm tensions: min ||t||^2 subject to W t = w, t_min <= t <= t_max.

    :func:`nearest_bounded_tensions` with target 0.

    Parameters
    ----------
    W, w, t_min, t_max
        As for :func:`closed_form`.
    reference_tension : ignored
        Accepted for a common signature.
    max_iterations : int, optional
        Active-set iterations allowed; default 10 (N + m).
    """
    rows, w, lo, hi, _ = _problem(W, w, t_min, t_max)
    return nearest_bounded_tensions(rows, w, lo, hi, [0.0] * len(lo), max_iterations)


def nearest_bounded_tensions(W, w, t_min, t_max, target, max_iterations: int | None = None,
                             ) -> TensionSolution:
    """min ||t - target||^2 subject to W t = w, t_min <= t <= t_max, by a primal active set.

    The strictly convex QP has one solution when (T1) is feasible. When the nearest tensions
    with W t = w alone lie within the bounds, they are that solution, returned at once. Else
    the method (Nocedal &
    Wright, *Numerical Optimization*, 2nd ed., alg. 16.3) keeps a feasible t and a working set
    of cables held at a bound; it starts from the tensions of the margin LP
    (:func:`tension_margin`, feasible when the margin is >= 0) with the cables at a bound in the
    working set. Each iteration solves the equality-constrained problem of the free cables F,
    t_F* = argmin ||t_F - target_F|| subject to W_F t_F = w - W_B t_B
    (:func:`linalg.nearest_solution`, any rank of W_F), and

    - if t_F* != t_F: steps towards t_F* as far as the bounds allow; a cable that blocks the
      step joins the working set;
    - else: computes the multipliers lambda of W_F^T lambda = -(t_F - target_F) (least squares)
      and the bound multipliers z_j = (t_j - target_j) + W_j . lambda of the working set; a cable
      at t_min needs z_j >= 0, at t_max z_j <= 0; the cable with the most negative signed
      multiplier is released, and when there is none, t is optimal (the KKT conditions hold).

    Parameters
    ----------
    W, w, t_min, t_max
        As for :func:`closed_form`.
    target : sequence of N floats
        Tensions to be nearest to [N]: 0 for minimum norm, :func:`mid_range_tensions` for
        the QP that Pott's closed forms approximate.
    max_iterations : int, optional
        Active-set iterations allowed; default 10 (N + m). When reached, t is feasible but may
        not be optimal, and the message says so.
    """
    rows, w, lo, hi, tol = _problem(W, w, t_min, t_max)
    m, n = len(rows), len(lo)
    target = list(_finite_vector(target, n, "target tensions"))
    limit = 10 * (n + m) if max_iterations is None else int(max_iterations)
    # The nearest tensions with no cable at a bound, when they are within the bounds, are the
    # optimum (the KKT conditions hold with an empty working set): no start point is needed.
    unbounded, _ = linalg.nearest_solution(rows, w, target)
    if (math.isfinite(sum(unbounded)) and all(a <= v <= b for v, a, b in zip(unbounded, lo, hi))
            and max(abs(math.fsum(row[j] * unbounded[j] for j in range(n)) - wi)
                    for row, wi in zip(rows, w)) <= tol):
        return TensionSolution(tuple(unbounded), True, "qp", 1, "")
    start = tension_margin(rows, w, lo, hi)
    if not start.margin >= -tol:
        why = start.message or (f"no tensions within the bounds make the wrench: the tension "
                                f"margin is {start.margin:.6g} N")
        return TensionSolution(start.tensions, False, "qp", 0, why)
    t = [min(max(v, a), b) for v, a, b in zip(start.tensions, lo, hi)]
    fixed = {}  # cable -> the bound it is held at
    for j in range(n):
        if t[j] - lo[j] <= tol:
            t[j] = fixed[j] = lo[j]
        elif hi[j] - t[j] <= tol:
            t[j] = fixed[j] = hi[j]
    step_tol = 1e-12 * (1.0 + max(abs(v) for v in t) + max(abs(v) for v in target))
    for iteration in range(1, limit + 1):
        free = [j for j in range(n) if j not in fixed]
        rhs = [wi - math.fsum(row[j] * t[j] for j in fixed) for wi, row in zip(w, rows)]
        if free:
            sub = _columns(rows, free)
            goal, _ = linalg.nearest_solution(sub, rhs, [target[j] for j in free])
        else:
            sub, goal = None, []
        p = [g - t[j] for g, j in zip(goal, free)]
        if max((abs(v) for v in p), default=0.0) <= step_tol:
            g_free = [t[j] - target[j] for j in free]
            if free:
                lam, _ = linalg.nearest_solution(linalg.transpose(sub), [-v for v in g_free],
                                                 [0.0] * m)
            else:
                lam = [0.0] * m
            worst, release = -1e-9 * (1.0 + max(abs(v) for v in t)), None
            for j in sorted(fixed):
                z = t[j] - target[j] + math.fsum(rows[k][j] * lam[k] for k in range(m))
                signed = z if fixed[j] == lo[j] else -z
                if signed < worst:
                    worst, release = signed, j
            if release is None:
                return TensionSolution(tuple(t), True, "qp", iteration, "")
            del fixed[release]
            continue
        alpha, block = 1.0, None
        for j, pj in zip(free, p):
            if pj < 0.0 and math.isfinite(lo[j]):
                a = (lo[j] - t[j]) / pj
            elif pj > 0.0 and math.isfinite(hi[j]):
                a = (hi[j] - t[j]) / pj
            else:
                continue
            if a < alpha:
                alpha, block = max(a, 0.0), j
        for j, pj in zip(free, p):
            t[j] += alpha * pj
        if block is not None:
            t[block] = fixed[block] = lo[block] if p[free.index(block)] < 0.0 else hi[block]
    return TensionSolution(tuple(t), True, "qp", limit,
                           f"active set stopped at the iteration limit {limit}: the tensions are "
                           "feasible but may not be the minimum")


def distribute_tensions(method: str, W, w, t_min, t_max, **options) -> TensionSolution:
    """Tensions by the method named ``method`` in ``DISTRIBUTION_METHODS``.

    Raises
    ------
    ValueError
        If no method has that name.
    """
    try:
        entry = DISTRIBUTION_METHODS[method]
    except KeyError:
        raise ValueError(f"tension distribution method = {method!r} is unknown: allowed "
                         f"{', '.join(DISTRIBUTION_METHODS)}") from None
    return entry.function(W, w, t_min, t_max, **options)


# --- the tension margin -------------------------------------------------------------------
def tension_margin(W, w, t_min, t_max, max_iterations: int | None = None) -> TensionMargin:
    """Tension margin: max s such that W t = w, t_min + s <= t <= t_max - s for some t.

    Only the lower side t_min + s <= t counts for a cable with t_max = inf. The LP in standard
    form for :func:`linalg.simplex` substitutes t = t_min + s 1 + y with y >= 0 and s = s+ - s-
    (free sign):

        max s+ - s-  subject to  W y + (W 1)(s+ - s-) = w - W t_min,
                                 y_i + 2 (s+ - s-) + z_i = t_max,i - t_min,i  (finite t_max,i),
                                 y, s+, s-, z >= 0.

    It is feasible whenever W t = w has a solution (take s small enough); it is unbounded
    exactly when every t_max is infinite and W v = 0 for some v > 0 (the margin is then +inf).

    Parameters
    ----------
    W, w, t_min, t_max
        As for :func:`closed_form`.
    max_iterations : int, optional
        Simplex pivots per phase; default that of :func:`linalg.simplex`.

    Returns
    -------
    TensionMargin
    """
    rows, w, lo, hi, tol = _problem(W, w, t_min, t_max)
    m, n = len(rows), len(lo)
    upper = [j for j in range(n) if math.isfinite(hi[j])]
    n_var = n + 2 + len(upper)  # y (n), s+, s-, z (one per finite t_max)
    sp, sm = n, n + 1
    a_eq, b_eq = [], []
    for row, wi in zip(rows, w):
        total = math.fsum(row)
        a_eq.append(list(row) + [total, -total] + [0.0] * len(upper))
        b_eq.append(wi - linalg.dot(row, lo))
    for k, j in enumerate(upper):
        line = [0.0] * n_var
        line[j], line[sp], line[sm], line[n + 2 + k] = 1.0, 2.0, -2.0, 1.0
        a_eq.append(line)
        b_eq.append(hi[j] - lo[j])
    cost = [0.0] * n_var
    cost[sp], cost[sm] = -1.0, 1.0
    lp = linalg.simplex(cost, a_eq, b_eq, max_iterations)

    def tensions(x):
        s = x[sp] - x[sm]
        return s, tuple(lo[j] + s + x[j] for j in range(n))

    if lp.status == "phase1_iteration_limit":
        return TensionMargin(math.nan, _nan(n), lp.iterations,
                             f"simplex found no feasible vertex within {lp.iterations} pivots")
    if lp.status == "infeasible":
        return TensionMargin(-math.inf, _nan(n), lp.iterations,
                             "the wrench is outside the span of the cable directions: "
                             "no tensions, bounded or not, make it (W has rank < m)")
    if lp.status == "unbounded":
        rate = lp.ray[sp] - lp.ray[sm]
        s0 = lp.x[sp] - lp.x[sm]
        theta = max(0.0, -s0) / rate if rate > 0.0 else 0.0
        _, t = tensions([xi + theta * di for xi, di in zip(lp.x, lp.ray)])
        return TensionMargin(math.inf, t, lp.iterations, "")
    s, t = tensions(lp.x)
    message = "" if lp.status == "optimal" else (
        f"simplex stopped at its iteration limit after {lp.iterations} pivots: the margin "
        "is a lower bound")
    return TensionMargin(s, t, lp.iterations, message)
