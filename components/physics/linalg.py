"""Small dense linear algebra on plain floats: what the tension distribution needs.

Matrices are sequences of rows (lists or tuples of floats), vectors are sequences of floats;
results are lists. The sizes are those of a cable robot's structure matrix, m x N with
m = 3 (point mass) or 6 (rigid body) and N cables, so the plain O(n^3) algorithms are the right
tools: numpy's per-call overhead would dominate at these sizes, and the FMUs carry the standard
library only.

- :func:`lu_factor` / :func:`lu_solve` / :func:`solve`: Gaussian elimination with partial
  pivoting, A = P^T L U (Golub & Van Loan, *Matrix Computations*, 4th ed., alg. 3.4.1);
- :func:`cholesky` / :func:`cholesky_solve`: A = L L^T of a symmetric positive definite matrix
  (ibid., alg. 4.2.1);
- :func:`pseudo_inverse` / :func:`min_norm_solution`: the right pseudo-inverse
  A^+ = A^T (A A^T)^-1 of a full-row-rank m x n matrix (m <= n), through the Cholesky factor of
  A A^T;
- :func:`row_space_basis` / :func:`nearest_solution`: an orthonormal basis of the row space by
  modified Gram-Schmidt with re-orthogonalisation and a rank tolerance (ibid., §5.2.8), and
  with it the point of {y : A y = b} nearest to a given point for any rank of A;
- :func:`simplex`: a dense two-phase tableau simplex with Bland's rule for small linear
  programs (the tension margin).
"""
from __future__ import annotations

import math
from typing import NamedTuple

#: Relative size below which a pivot or a Gram-Schmidt residual counts as zero.
RANK_TOLERANCE = 1e-12


class SingularMatrixError(ArithmeticError):
    """A matrix that must be invertible (or of full row rank) is singular to working precision."""


def shape(a) -> tuple[int, int]:
    """(rows, columns) of the matrix ``a``.

    Raises
    ------
    ValueError
        If the rows do not all have the same length, or there are none.
    """
    rows = len(a)
    if rows == 0:
        raise ValueError("matrix has no rows")
    cols = len(a[0])
    for i, row in enumerate(a):
        if len(row) != cols:
            raise ValueError(f"matrix row {i + 1} has {len(row)} elements, row 1 has {cols}")
    return rows, cols


def transpose(a) -> list[list[float]]:
    """a^T."""
    return [list(col) for col in zip(*a)]


def dot(a, b) -> float:
    """a . b for vectors of any (equal) length."""
    return math.fsum(x * y for x, y in zip(a, b))


def matvec(a, x) -> list[float]:
    """a x."""
    return [dot(row, x) for row in a]


def matmul(a, b) -> list[list[float]]:
    """a b."""
    cols = transpose(b)
    return [[dot(row, col) for col in cols] for row in a]


def gram(a) -> list[list[float]]:
    """a a^T (symmetric, computed once per pair)."""
    n = len(a)
    out = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            out[i][j] = out[j][i] = dot(a[i], a[j])
    return out


def lu_factor(a) -> tuple[list[list[float]], list[int]]:
    """LU factorisation with partial pivoting of the square matrix ``a``.

    Returns
    -------
    lu : list of lists
        U on and above the diagonal, the multipliers of unit lower-triangular L below it.
    perm : list of int
        Row i of P A is row ``perm[i]`` of A.

    Raises
    ------
    SingularMatrixError
        If a pivot is zero relative to the largest entry of its column's remaining part and of
        ``a`` (``RANK_TOLERANCE``).
    """
    n, cols = shape(a)
    if n != cols:
        raise ValueError(f"lu_factor needs a square matrix, got {n} x {cols}")
    lu = [[float(v) for v in row] for row in a]
    perm = list(range(n))
    scale = max(abs(v) for row in lu for v in row)
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(lu[i][k]))
        if abs(lu[p][k]) <= RANK_TOLERANCE * scale or scale == 0.0:
            raise SingularMatrixError(f"matrix is singular: no pivot in column {k + 1}")
        if p != k:
            lu[k], lu[p] = lu[p], lu[k]
            perm[k], perm[p] = perm[p], perm[k]
        pivot_row = lu[k]
        pivot = pivot_row[k]
        for i in range(k + 1, n):
            row = lu[i]
            f = row[k] / pivot
            row[k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    row[j] -= f * pivot_row[j]
    return lu, perm


def lu_solve(lu, perm, b) -> list[float]:
    """Solve A y = b from the factors of :func:`lu_factor`."""
    n = len(lu)
    y = [float(b[perm[i]]) for i in range(n)]
    for i in range(n):  # L z = P b (unit diagonal)
        row = lu[i]
        y[i] -= math.fsum(row[j] * y[j] for j in range(i))
    for i in reversed(range(n)):  # U y = z
        row = lu[i]
        y[i] = (y[i] - math.fsum(row[j] * y[j] for j in range(i + 1, n))) / row[i]
    return y


def solve(a, b) -> list[float]:
    """Solve the square system A y = b by LU with partial pivoting.

    Raises
    ------
    SingularMatrixError
        If A is singular to working precision.
    """
    lu, perm = lu_factor(a)
    if len(b) != len(lu):
        raise ValueError(f"right-hand side has {len(b)} elements, the matrix {len(lu)} rows")
    return lu_solve(lu, perm, b)


def cholesky(a) -> list[list[float]]:
    """Lower-triangular L with L L^T = A, for symmetric positive definite A.

    Raises
    ------
    SingularMatrixError
        If A is not positive definite to working precision: a diagonal pivot is below
        ``RANK_TOLERANCE`` times the largest diagonal entry of A.
    """
    n, cols = shape(a)
    if n != cols:
        raise ValueError(f"cholesky needs a square matrix, got {n} x {cols}")
    scale = max(abs(float(a[i][i])) for i in range(n))
    low = [[0.0] * n for _ in range(n)]
    for j in range(n):
        row_j = low[j]
        d = float(a[j][j]) - math.fsum(v * v for v in row_j[:j])
        if not d > RANK_TOLERANCE * scale:
            raise SingularMatrixError(f"matrix is not positive definite: pivot {j + 1} is {d!r}")
        row_j[j] = math.sqrt(d)
        for i in range(j + 1, n):
            row_i = low[i]
            row_i[j] = (float(a[i][j]) - math.fsum(row_i[k] * row_j[k] for k in range(j))) / row_j[j]
    return low


def cholesky_solve(low, b) -> list[float]:
    """Solve L L^T y = b from the factor of :func:`cholesky`."""
    n = len(low)
    z = [0.0] * n
    for i in range(n):
        row = low[i]
        z[i] = (float(b[i]) - math.fsum(row[j] * z[j] for j in range(i))) / row[i]
    y = [0.0] * n
    for i in reversed(range(n)):
        y[i] = (z[i] - math.fsum(low[j][i] * y[j] for j in range(i + 1, n))) / low[i][i]
    return y


def min_norm_solution(a, b) -> list[float]:
    """A^+ b = A^T (A A^T)^-1 b, the smallest-norm solution of A y = b for full-row-rank A.

    Parameters
    ----------
    a : m x n matrix, m <= n, of full row rank
    b : sequence of m floats

    Raises
    ------
    SingularMatrixError
        If A A^T is not positive definite (A is not of full row rank).
    """
    m, n = shape(a)
    if m > n:
        raise ValueError(f"min_norm_solution needs rows <= columns, got {m} x {n}")
    if len(b) != m:
        raise ValueError(f"right-hand side has {len(b)} elements, the matrix {m} rows")
    lam = cholesky_solve(cholesky(gram(a)), b)
    return [math.fsum(a[i][j] * lam[i] for i in range(m)) for j in range(n)]


def pseudo_inverse(a) -> list[list[float]]:
    """A^+ = A^T (A A^T)^-1 (n x m) of a full-row-rank m x n matrix A, m <= n.

    Raises
    ------
    SingularMatrixError
        If A is not of full row rank.
    """
    m, n = shape(a)
    if m > n:
        raise ValueError(f"pseudo_inverse needs rows <= columns, got {m} x {n}")
    low = cholesky(gram(a))
    cols = [cholesky_solve(low, [1.0 if i == k else 0.0 for i in range(m)]) for k in range(m)]
    # (A A^T)^-1 is symmetric: its column k is cols[k]; A^+[j][k] = sum_i A[i][j] inv[i][k].
    return [[math.fsum(a[i][j] * cols[k][i] for i in range(m)) for k in range(m)] for j in range(n)]


def row_space_basis(a, rtol: float = 1e-10) -> tuple[list[list[float]], list[list[float]], list[int]]:
    """Orthonormal basis of the row space of A, by modified Gram-Schmidt twice over.

    A row whose residual after orthogonalisation against the earlier basis vectors is at most
    ``rtol`` times the largest row norm of A counts as dependent and adds no vector.

    Returns
    -------
    basis : list of k rows
        Orthonormal vectors q_1..q_k (k = numerical rank of A) spanning the rows of A.
    coefficients : m x k matrix
        C with A = C Q (row i of A is sum_j C[i][j] q_j, up to the dropped residuals); its rows
        ``pivots`` form a lower-triangular k x k matrix with a positive diagonal.
    pivots : list of k int
        The rows of A that gave a basis vector (independent rows, in order).
    """
    m, n = shape(a)
    scale = max(math.sqrt(dot(row, row)) for row in a)
    basis: list[list[float]] = []
    coefficients = []
    pivots = []
    for i, row in enumerate(a):
        v = [float(x) for x in row]
        c = [0.0] * m
        for _ in range(2):  # "twice is enough" (Giraud, Langou, Rozloznik 2005)
            for j, q in enumerate(basis):
                r = dot(q, v)
                c[j] += r
                v = [vi - r * qi for vi, qi in zip(v, q)]
        length = math.sqrt(dot(v, v))
        if scale > 0.0 and length > rtol * scale:
            c[len(basis)] = length
            basis.append([vi / length for vi in v])
            pivots.append(i)
        coefficients.append(c)
    k = len(basis)
    return basis, [c[:k] for c in coefficients], pivots


def nearest_solution(a, b, r, rtol: float = 1e-10) -> tuple[list[float], float]:
    """The point y of {y : A y = b} nearest to r, for A of any rank.

    With the orthonormal basis Q of the row space of A (:func:`row_space_basis`), y = r + Q^T c
    where c solves the lower-triangular system of the independent rows, C_p c = (b - A r)_p: the
    step from r lies in the row space, so it is the shortest one. When A y = b has no solution
    (a dependent row of b that disagrees), y satisfies the independent rows and ``residual``
    reports the mismatch.

    Returns
    -------
    y : list of n floats
    residual : float
        ||A y - b||, zero (to rounding) when the system is consistent.
    """
    m, n = shape(a)
    if len(b) != m or len(r) != n:
        raise ValueError(f"nearest_solution: sizes {m} x {n}, b has {len(b)}, r has {len(r)}")
    basis, coeff, pivots = row_space_basis(a, rtol)
    r = [float(v) for v in r]
    c = []
    for k, i in enumerate(pivots):  # forward substitution on the pivot rows of C
        d = float(b[i]) - dot(a[i], r)
        row = coeff[i]
        c.append((d - math.fsum(row[j] * c[j] for j in range(k))) / row[k])
    y = [r[j] + math.fsum(c[i] * basis[i][j] for i in range(len(basis))) for j in range(n)]
    res = [dot(row, y) - float(bi) for row, bi in zip(a, b)]
    return y, math.sqrt(dot(res, res))


# --- linear programming -------------------------------------------------------------------
class LinearProgram(NamedTuple):
    """Outcome of :func:`simplex`.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"infeasible"``, ``"unbounded"``, ``"iteration_limit"`` (in phase 2:
        ``x`` is feasible) or ``"phase1_iteration_limit"`` (``x`` is not feasible).
    x : list of floats
        The optimal vertex (optimal), the last vertex (unbounded, iteration limits), or the
        end of phase 1 (infeasible: a point that minimises the sum of infeasibilities).
    objective : float
        c . x at ``x``.
    iterations : int
        Simplex pivots of both phases.
    ray : list of floats or None
        When unbounded: a direction d >= 0 with A d = 0 and c . d < 0, so that x + theta d is
        feasible for every theta >= 0 and the objective falls without bound; else None.
    """

    status: str
    x: list
    objective: float
    iterations: int
    ray: list | None


def _pivot(rows, cost, basis, r, q):
    """Make column q basic in row r of the tableau ``rows`` (cost row ``cost``)."""
    prow = rows[r]
    inv = 1.0 / prow[q]
    prow[:] = [v * inv for v in prow]
    prow[q] = 1.0
    for i, row in enumerate(rows):
        if i != r:
            f = row[q]
            if f != 0.0:
                row[:] = [v - f * pv for v, pv in zip(row, prow)]
                row[q] = 0.0
    f = cost[q]
    if f != 0.0:
        cost[:] = [v - f * pv for v, pv in zip(cost, prow)]
        cost[q] = 0.0
    basis[r] = q


def _run_simplex(rows, cost, basis, allowed, limit, tol_cost, tol_pivot):
    """Pivot by Bland's rule until optimal; returns (status, iterations, entering column)."""
    iterations = 0
    while True:
        q = next((j for j in allowed if cost[j] < -tol_cost), None)
        if q is None:
            return "optimal", iterations, None
        if iterations >= limit:
            return "iteration_limit", iterations, None
        best, candidates = math.inf, []
        for i, row in enumerate(rows):
            if row[q] > tol_pivot:
                ratio = row[-1] / row[q]
                if not candidates or ratio < best - 1e-12 * (1.0 + abs(best)):
                    best, candidates = ratio, [i]
                elif ratio <= best + 1e-12 * (1.0 + abs(best)):
                    candidates.append(i)
        if not candidates:
            return "unbounded", iterations, q
        r = min(candidates, key=lambda i: basis[i])  # Bland: leave the smallest index
        _pivot(rows, cost, basis, r, q)
        iterations += 1


def simplex(c, a_eq, b_eq, max_iterations: int | None = None) -> LinearProgram:
    """Minimise c . x subject to A x = b, x >= 0: dense two-phase tableau simplex.

    Phase 1 minimises the sum of one artificial variable per row from the basis of the
    artificials (rows are first signed so that b >= 0); phase 2 minimises c . x from the
    feasible vertex it ends on, after pivoting the artificials left in the basis out of it (a
    row where that is impossible is redundant and is dropped). Both phases choose the entering
    and the leaving variable by Bland's smallest-index rule, which cannot cycle (Bland 1977;
    Chvatal, *Linear Programming*, 1983, ch. 3).

    Parameters
    ----------
    c : sequence of n floats
        Costs.
    a_eq : m x n matrix
        Equality constraints.
    b_eq : sequence of m floats
        Right-hand sides.
    max_iterations : int, optional
        Pivots allowed per phase; default 50 (m + n).

    Returns
    -------
    LinearProgram
    """
    m, n = shape(a_eq)
    if len(c) != n or len(b_eq) != m:
        raise ValueError(f"simplex: A is {m} x {n}, c has {len(c)}, b has {len(b_eq)} elements")
    limit = 50 * (m + n) if max_iterations is None else int(max_iterations)
    scale_a = max(1.0, max(abs(float(v)) for row in a_eq for v in row))
    scale_b = max(1.0, max(abs(float(v)) for v in b_eq))
    scale_c = max(1.0, max(abs(float(v)) for v in c))
    tol_pivot = 1e-11 * scale_a
    rows = []
    for i in range(m):
        sign = -1.0 if b_eq[i] < 0.0 else 1.0
        art = [0.0] * m
        art[i] = 1.0
        rows.append([sign * float(v) for v in a_eq[i]] + art + [sign * float(b_eq[i])])
    basis = [n + i for i in range(m)]
    # Phase 1 cost row: reduced costs of sum(artificials) with the artificials basic.
    cost = [-math.fsum(row[j] for row in rows) for j in range(n)] + [0.0] * m
    cost.append(-math.fsum(row[-1] for row in rows))
    status, it1, _ = _run_simplex(rows, cost, basis, range(n), limit, 1e-11 * scale_a, tol_pivot)
    x = _vertex(rows, basis, n)
    if status == "iteration_limit":
        return LinearProgram("phase1_iteration_limit", x, dot(c, x), it1, None)
    if -cost[-1] > 1e-9 * scale_b * scale_a:
        return LinearProgram("infeasible", x, dot(c, x), it1, None)
    for r in reversed(range(len(rows))):  # drive the artificials out of the basis
        if basis[r] >= n:
            q = max(range(n), key=lambda j: abs(rows[r][j]))
            if abs(rows[r][q]) > tol_pivot:
                _pivot(rows, cost, basis, r, q)
            else:
                del rows[r], basis[r]
    cost = [float(v) for v in c] + [0.0] * m + [0.0]
    for row, j in zip(rows, basis):
        f = cost[j]
        if f != 0.0:
            cost[:] = [v - f * rv for v, rv in zip(cost, row)]
            cost[j] = 0.0
    status, it2, q = _run_simplex(rows, cost, basis, range(n), limit, 1e-11 * scale_c, tol_pivot)
    x = _vertex(rows, basis, n)
    ray = None
    if status == "unbounded":
        ray = [0.0] * n
        ray[q] = 1.0
        for row, j in zip(rows, basis):
            ray[j] = -row[q]
    return LinearProgram(status, x, dot(c, x), it1 + it2, ray)


def _vertex(rows, basis, n) -> list[float]:
    """The basic solution of the tableau: basic variables at their right-hand side, others 0."""
    x = [0.0] * n
    for row, j in zip(rows, basis):
        if j < n:
            x[j] = max(row[-1], 0.0)
    return x
