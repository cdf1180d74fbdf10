"""PID tuning on Dask: Kp, Ki, Kd that minimise a cost, within bounds that keep the loop stable.

**The bounds.** Winch i obeys J q̈ = ζ − r τ − f_v q̇. For slow motion the cables are stiff and
the EE's mass is reflected to the winch, so the loop PID + winch is about

    J_eff q⃛ + (f_v + Kd) q̈ + Kp q̇ + Ki q = ...,    J_eff = J + m r²

(0.051 kg·m² with the defaults; an estimate: the real reflected inertia depends on the pose
through the wrench matrix). Three conditions follow, and the search space is built so that
every point meets them:

1. the PID runs behind a zero-order hold of one communication step h: the derivative term acts
   on the bare winch inertia J (the cables isolate it from the EE at high frequency), and over
   one step the rate error is multiplied by about 1 − Kd h / J. Kd h / J ≤ 1.5 keeps that
   factor within [−0.5, 1]: Kd ≤ 1.5 J / h = 1.5 N·m·s/rad at J = 1e-3 kg·m², h = 1 ms (the
   paper's rigid gain sits on this bound);
2. the proportional-derivative loop is well damped: ζ = (f_v + Kd) / (2 √(Kp J_eff)) ≥ 0.4, i.e.
   Kd ≥ 0.8 √(Kp J_eff) − f_v (the paper's gains have ζ = 1.9, 0.55 and 0.58);
3. the integral keeps a margin of 2 on the Routh-Hurwitz condition of the cubic above,
   (f_v + Kd) Kp > J_eff Ki: Ki ≤ 0.5 (f_v + Kd) Kp / J_eff.

Plus the box Kp ∈ [0.05, 20] N·m/rad, Ki ∈ [1e-3, 5] N·m/(rad·s), Kd ≥ 0.01 N·m·s/rad. A
point u of the unit cube maps to gains by: Kp log-uniform in its box; Kd log-uniform between
the bound of (2) (at least 0.01) and that of (1); Ki log-uniform between 1e-3 and the smaller
of 5 and the bound of (3).

**The method** (:func:`minimise`): a seeded Latin-hypercube batch (with the scenario's own
gains when they lie inside the bounds), then trust-region rounds around the best point: the
minimum of a quadratic fitted to the nearest evaluations, and points at distance σ along random
orthogonal directions; σ grows after a round that improves and halves after one that does not.
Every batch is submitted to Dask at once. Derivative-free, and
it never leaves the bounds.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...core.errors import CosimError, Interrupted
from ...core.execution import step_count
from ..outputs import OutputFolderError, check_output, claim_output, folder_owner
from ..schema import Scenario, ScenarioError, Study, Vary
from .engine import Engine, engine_context, fmu_messages_wanted, run_sample
from .plan import Plan, plan_study
from .rows import SampleRow
from .samples import canonical_digest

KP_BOX = (0.05, 20.0)  # N.m/rad
KI_BOX = (1e-3, 5.0)  # N.m/(rad.s)
KD_MIN = 0.01  # N.m.s/rad
KD_H_OVER_J = 1.5  # Kd h / J at most
ZETA_MIN = 0.4
RH_MARGIN = 0.5
COSTS = {"rms": "RMS ||delta p|| over the run [mm]",
         "ise": "integral of sum_i (q_ref,i - q_i)^2 dt over the run [rad^2 s]"}


@dataclass(frozen=True)
class WinchLoop:
    """Data of one winch loop that the bounds depend on (SI units)."""

    inertia: float  # J [kg m2]
    friction: float  # f_v [N m s/rad]
    reflected: float  # J + m r^2 [kg m2]
    step: float  # h [s]

    def kd_max(self) -> float:
        return KD_H_OVER_J * self.inertia / self.step

    def kd_min(self, kp: float) -> float:
        return max(KD_MIN, 2.0 * ZETA_MIN * math.sqrt(kp * self.reflected) - self.friction)

    def ki_max(self, kp: float, kd: float) -> float:
        return min(KI_BOX[1], RH_MARGIN * (self.friction + kd) * kp / self.reflected)

    def kp_max(self) -> float:
        """Largest Kp for which conditions (1) and (2) leave some Kd."""
        kp = ((self.kd_max() + self.friction) / (2.0 * ZETA_MIN)) ** 2 / self.reflected
        return min(KP_BOX[1], kp)

    def gains(self, u) -> tuple:
        """(Kp, Ki, Kd) of a point u = (u_p, u_i, u_d) of the unit cube."""
        up, ui, ud = (min(1.0, max(0.0, float(v))) for v in u)
        lo, hi = math.log(KP_BOX[0]), math.log(self.kp_max())
        kp = math.exp(lo + up * (hi - lo))
        dlo, dhi = math.log(self.kd_min(kp)), math.log(self.kd_max())
        kd = math.exp(dlo + ud * (dhi - dlo))
        ilo, ihi = math.log(KI_BOX[0]), math.log(self.ki_max(kp, kd))
        return kp, math.exp(ilo + ui * (ihi - ilo)), kd

    def point(self, kp: float, ki: float, kd: float):
        """The unit-cube point of (Kp, Ki, Kd), or None when the gains break a bound."""
        if not (KP_BOX[0] <= kp <= self.kp_max() * (1 + 1e-12)):
            return None
        if not (self.kd_min(kp) * (1 - 1e-12) <= kd <= self.kd_max() * (1 + 1e-12)):
            return None
        if not (KI_BOX[0] * (1 - 1e-12) <= ki <= self.ki_max(kp, kd) * (1 + 1e-12)):
            return None
        lo, hi = math.log(KP_BOX[0]), math.log(self.kp_max())
        dlo, dhi = math.log(self.kd_min(kp)), math.log(self.kd_max())
        ud = 0.0 if dhi == dlo else (math.log(kd) - dlo) / (dhi - dlo)
        ilo, ihi = math.log(KI_BOX[0]), math.log(self.ki_max(kp, kd))
        ui = 0.0 if ihi == ilo else (math.log(ki) - ilo) / (ihi - ilo)
        return (min(1.0, (math.log(kp) - lo) / (hi - lo)), min(1.0, max(0.0, ui)),
                min(1.0, max(0.0, ud)))

    def bounds(self) -> dict:
        """The bounds in numbers, for tuned.json."""
        return {"J_kg_m2": self.inertia, "f_v_N_m_s_per_rad": self.friction,
                "J_eff_kg_m2": self.reflected, "step_size_s": self.step,
                "kp_N_m_per_rad": [KP_BOX[0], self.kp_max()],
                "kd_N_m_s_per_rad": [KD_MIN, self.kd_max()],
                "ki_N_m_per_rad_s": list(KI_BOX),
                "kd_min_rule": f"Kd >= max({KD_MIN}, 2*{ZETA_MIN}*sqrt(Kp*J_eff) - f_v)",
                "kd_max_rule": f"Kd*h/J <= {KD_H_OVER_J}",
                "ki_max_rule": f"Ki <= min({KI_BOX[1]}, {RH_MARGIN}*(f_v + Kd)*Kp/J_eff)"}


def _quadratic_features(X):
    X = np.atleast_2d(X)
    d = X.shape[1]
    cols = [np.ones(len(X))] + [X[:, i] for i in range(d)]
    cols += [X[:, i] * X[:, j] for i in range(d) for j in range(i, d)]
    return np.column_stack(cols)


def _model_minimum(history, centre, sigma):
    """Minimum of a quadratic fitted (least squares) to the evaluations nearest ``centre``,
    inside the trust region |x - centre|_inf <= sigma of the unit cube; None if too few."""
    from scipy.optimize import minimize
    d = len(centre)
    n_feat = (d + 1) * (d + 2) // 2
    done = [h for h in history if math.isfinite(h["cost"])]
    if len(done) < n_feat + d:
        return None
    X = np.array([h["x"] for h in done])
    y = np.array([h["cost"] for h in done])
    near = np.argsort(np.max(np.abs(X - centre), axis=1))[:max(n_feat + d, 2 * n_feat)]
    coef, *_ = np.linalg.lstsq(_quadratic_features(X[near]), y[near], rcond=None)
    if not np.all(np.isfinite(coef)):
        return None
    lo, hi = np.clip(centre - sigma, 0, 1), np.clip(centre + sigma, 0, 1)
    res = minimize(lambda x: float((_quadratic_features(x) @ coef)[0]), centre, method="L-BFGS-B",
                   bounds=list(zip(lo, hi)))
    return tuple(map(float, np.clip(res.x, lo, hi)))


def _first_batch(dim: int, n0: int, x0, rng) -> list:
    """``x0`` (when given), then a seeded Latin hypercube: ``n0`` points in all."""
    from scipy.stats import qmc
    points = [tuple(float(v) for v in x0)] if x0 is not None else []
    if n0 > len(points):
        lhs = qmc.LatinHypercube(d=dim, seed=rng).random(n0 - len(points))
        points += [tuple(map(float, p)) for p in lhs]
    return points[:n0]


def _trust_region_batch(history, best, sigma: float, n: int, rng) -> list:
    """The model minimum (when there is one) and points at distance σ around the best point,
    along random orthogonal directions (both signs), clipped to the unit cube."""
    centre = np.array(best["x"])
    dim = len(centre)
    cands = []
    model = _model_minimum(history, centre, sigma) if math.isfinite(best["cost"]) else None
    if model is not None and np.max(np.abs(np.array(model) - centre)) > 1e-12:
        cands.append(model)
    q, _ = np.linalg.qr(rng.standard_normal((dim, dim)))
    dirs = [s * q[:, j] for j in range(dim) for s in (1.0, -1.0)]
    while len(cands) < n:
        step = dirs.pop(0) if dirs else rng.standard_normal(dim) / math.sqrt(dim)
        cands.append(tuple(map(float, np.clip(centre + sigma * step, 0.0, 1.0))))
    return cands[:n]


def minimise(evaluate, dim: int, budget: int, batch: int, seed: int = 0, x0=None,
             initial: int | None = None, sigma: float = 0.15, sigma_min: float = 1e-4,
             sigma_max: float = 0.4, on_round=None):
    """Minimise ``evaluate`` over the unit cube [0, 1]^dim with a budget of evaluations.

    A seeded Latin-hypercube batch (with ``x0``), then trust-region rounds around the best
    point so far, each one batch (:func:`_trust_region_batch`). σ grows × 1.5 after a round
    that improves, else shrinks × 0.5. Every candidate stays in the cube.

    Parameters
    ----------
    evaluate : callable
        List of points (each a tuple of ``dim`` floats) -> list of costs (inf for a failure);
        called once per batch, so it may evaluate the batch in parallel.
    budget : int
        Evaluations in all.
    batch : int
        Points per round (at least 2).
    x0 : sequence or None
        A point to include in the first batch (e.g. the current gains).
    initial : int or None
        Size of the first batch; default max(batch, 25 % of the budget).
    sigma, sigma_min, sigma_max : float
        First, smallest and largest trust-region radius (unit-cube coordinates).
    on_round : callable or None
        Called with the history after each batch.

    Returns
    -------
    best_x : tuple
    best_cost : float
    history : list of dict
        Every evaluation: ``x``, ``cost``, ``round``.
    """
    batch = max(2, batch)
    rng = np.random.default_rng(seed)
    n0 = min(budget, initial if initial is not None else max(batch, round(0.25 * budget)))
    history = []

    def run(points, round_no):
        for x, c in zip(points, evaluate(points)):
            c = float(c) if c is not None and math.isfinite(float(c)) else math.inf
            history.append({"x": list(x), "cost": c, "round": round_no})
        if on_round is not None:
            on_round(history)

    run(_first_batch(dim, n0, x0, rng), 0)
    best, round_no = min(history, key=lambda h: h["cost"]), 0
    while len(history) < budget:
        round_no += 1
        n = min(batch, budget - len(history))
        run(_trust_region_batch(history, best, sigma, n, rng), round_no)
        new = min(history[-n:], key=lambda h: h["cost"])
        if new["cost"] < best["cost"]:
            best, sigma = new, min(sigma_max, 1.5 * sigma)
        else:
            sigma = max(sigma_min, 0.5 * sigma)
    return tuple(best["x"]), best["cost"], history


def synthetic_cost(gains: dict, target: dict) -> float:
    """A cost with a known minimum, for checking :func:`minimise` through the engine:
    the sum over the gains of (log(g / g*))², zero at the target gains only."""
    return float(sum(math.log(max(g, 1e-300) / t) ** 2 if t > 0 else g ** 2
                     for key in ("kp", "ki", "kd") for g, t in zip(gains[key], target[key])))


def winch_loops(scenario, fmu_dir) -> list:
    """The three winch loops of the scenario's plant, from its nominal data."""
    from ..roles import cable_count
    from ..runner import resolve_fmus, variables_of
    every = variables_of(resolve_fmus(scenario, fmu_dir))
    cables = cable_count(every)
    if cables != 3:  # the loops, the gain space and the tasks are those of three winches
        raise ScenarioError(f"{scenario.source}: [robot] file: the robot has {cables} cables; tune "
                        "tunes the gains of robots of 3 cables only so far")
    variables = every["plant"]

    def value(name):
        for table in (scenario.parameters.get("plant", {}), scenario.robot):
            if name in table:
                return float(table[name])
        return float(variables[name].start)

    m, h = value("m"), scenario.simulation.step_size
    return [WinchLoop(inertia=value(f"J[{i}]"), friction=value(f"f_v[{i}]"),
                      reflected=value(f"J[{i}]") + m * value(f"r[{i}]") ** 2, step=h)
            for i in (1, 2, 3)]


class GainSpace:
    """Unit cube <-> gains: 3 unknowns (one set for all winches) or 9 (per winch)."""

    def __init__(self, loops, per_winch: bool):
        self.loops, self.per_winch = loops, per_winch
        self.dim = 9 if per_winch else 3

    def gains(self, x) -> dict:
        if self.per_winch:
            g = [loop.gains(x[3 * i:3 * i + 3]) for i, loop in enumerate(self.loops)]
        else:  # one set; its bounds are the tightest of the three winches'
            loop = min(self.loops, key=lambda w: (w.kd_max(), -w.reflected))
            g = [loop.gains(x)] * 3
        return {"kp": [v[0] for v in g], "ki": [v[1] for v in g], "kd": [v[2] for v in g]}

    def point(self, gains: dict):
        if self.per_winch:
            parts = [loop.point(gains["kp"][i], gains["ki"][i], gains["kd"][i])
                     for i, loop in enumerate(self.loops)]
            return None if any(p is None for p in parts) else tuple(v for p in parts for v in p)
        if len(set(gains["kp"])) > 1 or len(set(gains["ki"])) > 1 or len(set(gains["kd"])) > 1:
            return None
        loop = min(self.loops, key=lambda w: (w.kd_max(), -w.reflected))
        return loop.point(gains["kp"][0], gains["ki"][0], gains["kd"][0])


def _gain_study(scenario, stop_time) -> Study:
    sim = {"stop_time": stop_time} if stop_time is not None else {}
    vary = tuple(Vary(target="controller", name=k, draw="grid", values=(0.0,), entry=0)
                 for k in ("kp", "ki", "kd"))
    return Study(name=f"tune-{scenario.name}", scenarios=(scenario.source,), simulation=sim,
                 vary=vary, source=scenario.source)


class Tuner:
    """One tuning of a scenario's gains: its evaluations on an engine, and tuned.json.

    Parameters
    ----------
    scenario : Scenario
        The scenario (a file: its path is the base of the evaluations).
    plan : Plan
        The plan of the one-sample study of the scenario; its task is the template of every
        evaluation.
    space : GainSpace
        Unit cube <-> gains.
    cost : str
        A key of :data:`COSTS`.
    out_path : Path
        tuned.json.
    result : dict
        What tuned.json says besides the evaluations (updated here).
    bar : tqdm
        Progress, one tick per evaluation.
    kept : dict
        Evaluations of an interrupted tuning of the same set-up (:func:`gains_key` -> its
        entry in tuned.json): the search asks for the same gains again, and gets these instead
        of a new co-simulation.
    """

    def __init__(self, scenario: Scenario, plan: Plan, space: "GainSpace", cost: str,
                 out_path: Path, result: dict, bar, kept: dict | None = None):
        self.scenario, self.template, self.space = scenario, plan.tasks[0], space
        self.files, self.measure = plan.files, "rms_norm_mm" if cost == "rms" else "ise"
        self.out_path, self.result, self.bar = out_path, result, bar
        self.own = {k: list(getattr(scenario.controller, k)) for k in ("kp", "ki", "kd")}
        self.x_own = space.point(self.own)
        self.evaluations: list[dict] = []
        self.rounds = 0
        self.started = time.perf_counter()
        self.engine: Engine | None = None
        self.kept = dict(kept or {})

    def task(self, gains: dict, index: int):
        """The template task with other gains (PID and the reference FMU's predictor)."""
        scenario = self.template.sample_scenario
        controller = dataclasses.replace(scenario.controller, kp=tuple(gains["kp"]),
                                         ki=tuple(gains["ki"]), kd=tuple(gains["kd"]),
                                         gains_given=True)
        return dataclasses.replace(
            self.template, sample=index,
            sample_scenario=dataclasses.replace(scenario, controller=controller),
            values={f"controller.{k}": tuple(v) for k, v in gains.items()})

    def evaluate_gains(self, list_of_gains: list, round_no) -> list[float]:
        """Run every set of gains on the engine at once (those kept from an interrupted tuning
        are not run again); record and return their costs. Interrupted, the evaluations that
        finished are recorded before the interrupt goes on."""
        rows = [None] * len(list_of_gains)
        futures = {}
        for i, gains in enumerate(list_of_gains):
            if gains_key(gains) in self.kept:
                continue
            t = self.task(gains, len(self.evaluations) + i)
            key = f"cdpr-tune-{self.scenario.name}-{t.sample}-{time.time_ns()}"
            futures[self.engine.submit(run_sample, t, self.engine.blobs(self.files),
                                       fmu_messages_wanted(), key=key)] = (i, t)
        self.bar.update(len(list_of_gains) - len(futures))

        def on_result(tag, value):
            i, t = tag
            rows[i] = value if not isinstance(value, BaseException) else SampleRow(
                t.sample, t.scenario, "lost", t.values, error=f"{type(value).__name__}: {value}")
            self.bar.update(1)
        try:
            if futures:
                self.engine.gather_as_completed(futures, on_result)
        finally:  # also when interrupted: what finished is kept
            costs = [self._record(gains, row, round_no) for gains, row in zip(list_of_gains, rows)]
        return costs

    def _record(self, gains: dict, row, round_no) -> float:
        """Append the evaluation of ``gains`` (its row, or the one kept) and return its cost."""
        entry = self.kept.get(gains_key(gains))
        if entry is not None:
            entry = {**entry, "round": round_no, "resumed": True}
        elif row is not None:
            c = row.metrics[self.measure] if row.status == "completed" else math.inf
            entry = {"kp": gains["kp"], "ki": gains["ki"], "kd": gains["kd"],
                     "cost": c if math.isfinite(c) else None, "status": row.status,
                     "error": row.error, "round": round_no, "wall_time_s": row.wall_time_s}
        else:  # not finished (interrupted)
            return math.inf
        self.evaluations.append(entry)
        return entry["cost"] if entry["cost"] is not None else math.inf

    def evaluate_points(self, points: list) -> list[float]:
        """:func:`minimise`'s evaluation: the scenario's own gains exactly, not mapped back
        and forth; tuned.json is written after every batch."""
        gains = [self.own if self.x_own is not None and tuple(x) == tuple(self.x_own)
                 else self.space.gains(x) for x in points]
        costs = self.evaluate_gains(gains, self.rounds)
        self.rounds += 1
        self.write()
        return costs

    def write(self, final: bool = False) -> None:
        done = [e for e in self.evaluations if e["cost"] is not None]
        if done:
            best = min(done, key=lambda e: e["cost"])
            self.result.update(gains={k: best[k] for k in ("kp", "ki", "kd")}, cost=best["cost"])
        self.result.update(evaluations=self.evaluations, n_evaluations=len(self.evaluations),
                           n_failed=sum(e["cost"] is None for e in self.evaluations),
                           wall_time_s=time.perf_counter() - self.started, complete=final)
        # a temporary file beside it, then renamed: a kill mid-write leaves the last whole one
        tmp = self.out_path.with_name(f".{self.out_path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(self.result, indent=2) + "\n")
        os.replace(tmp, self.out_path)

    def run(self, engine: Engine, budget: int, seed: int) -> float:
        """Search on ``engine``; return the best cost (inf when every evaluation failed)."""
        self.engine = engine
        engine.wait_for_workers()
        self.result["workers"] = n_workers = max(1, engine.n_workers)
        if self.x_own is None:  # still measure the scenario's own gains, outside the search
            self.result["own_cost"] = self.evaluate_gains([self.own], "own")[0]
        _, c_best, _ = minimise(self.evaluate_points, self.space.dim, budget,
                                batch=max(2, 2 * n_workers), seed=seed, x0=self.x_own)
        if self.x_own is not None:
            own = self.evaluations[0]["cost"]
            self.result["own_cost"] = own if own is not None else math.inf
        return c_best


def gains_key(gains: dict) -> tuple:
    """The gains of an evaluation as one hashable value (the floats exactly)."""
    return tuple(float(v) for k in ("kp", "ki", "kd") for v in gains[k])


def _kept_evaluations(out_dir: Path, fingerprint: str, overwrite: bool) -> dict:
    """The evaluations in ``out_dir``'s tuned.json when it is an unfinished or finished tuning
    of the same set-up (``fingerprint``); {} when there is none or ``overwrite``.

    Raises
    ------
    OutputFolderError
        If tuned.json is that of another tuning, without ``overwrite``.
    """
    path = out_dir / "tuned.json"
    if overwrite or folder_owner(out_dir) != "tune" or not path.is_file():
        return {}
    try:
        old = json.loads(path.read_text())
    except ValueError as exc:
        raise OutputFolderError(f"{path}: not valid JSON ({exc}); use another --out folder, "
                                "or --overwrite to start over") from None
    if old.get("fingerprint") != fingerprint:
        raise OutputFolderError(
            f"{path} belongs to another tuning (scenario '{old.get('scenario')}', cost "
            f"{old.get('cost_name')}, budget {old.get('budget')}, seed {old.get('seed')}, or other "
            "FMUs, stop time or gains per winch); use another --out folder, or --overwrite to "
            "start over")
    return {gains_key(e): e for e in old.get("evaluations", []) if e.get("status") != "lost"}


def _check_arguments(scenario: Scenario, cost: str, stop_time: float | None) -> None:
    if cost not in COSTS:
        raise CosimError(f"cost '{cost}' is not allowed; allowed: {', '.join(COSTS)}")
    if stop_time is not None:
        try:
            step_count(scenario.simulation.start_time, stop_time, scenario.simulation.step_size)
        except CosimError as exc:
            raise CosimError(f"--stop-time {stop_time!r}: {exc}") from None
    if scenario.source == "<memory>" or not Path(scenario.source).is_file():
        raise CosimError("tune needs a scenario file (its path is the base of the samples)")


def tune_scenario(scenario, out_dir, fmu_dir="fmus", scheduler=None, workers=None,
                  budget: int = 48, per_winch: bool = False, cost: str = "rms",
                  stop_time: float | None = None, seed: int = 0, progress: bool = True,
                  engine: Engine | None = None, overwrite: bool = False) -> dict:
    """Tune the scenario's PID gains; write ``DIR/tuned.json`` after every batch.

    A tuned.json of the same set-up in ``out_dir`` (interrupted or not) is resumed: the search,
    seeded, asks for the same gains again and reuses their evaluations (``"resumed": true``)
    instead of running them. ``out_dir`` is claimed for ``tune`` (with ``overwrite``:
    :func:`~..outputs.claim_output`) once the scenario, the FMUs and the cluster are checked.

    Each evaluation is the scenario with other gains (in the PID and in the reference FMU's
    predictor copy, as ``[controller]`` sets them), run to ``stop_time`` on the Dask cluster.

    Returns
    -------
    dict
        The content of tuned.json: ``gains``, ``cost``, ``own_gains``, ``own_cost``,
        ``bounds``, ``evaluations`` (every one: gains, cost, status, error, round).

    Raises
    ------
    CosimError
        If the scenario cannot be run, or every evaluation failed.
    Interrupted
        On Ctrl-C (or SIGTERM), once tuned.json holds what finished (complete = false).
    """
    from ..reproduce import ensure_fmus
    from tqdm import tqdm
    _check_arguments(scenario, cost, stop_time)
    out_dir = Path(out_dir)
    ensure_fmus(fmu_dir)
    plan = plan_study(_gain_study(scenario, stop_time), fmu_dir,
                      measures=("ise",) if cost == "ise" else ())
    space = GainSpace(winch_loops(scenario, fmu_dir), per_winch)
    sim = scenario.simulation
    result = {"command": "tune", "scenario": scenario.name, "source": scenario.source,
              "cost_name": cost,
              "cost_definition": COSTS[cost], "per_winch": per_winch,
              "stop_time_s": stop_time if stop_time is not None else sim.stop_time,
              "step_size_s": sim.step_size, "budget": budget, "seed": seed,
              "bounds": [w.bounds() for w in space.loops], "own_gains": None,
              "own_gains_inside_bounds": None, "complete": False}
    result["fingerprint"] = canonical_digest({k: result[k] for k in (
        "cost_name", "per_winch", "stop_time_s", "budget", "seed")} | {"plan": plan.fingerprint})
    inputs = [scenario.source, *plan.files.values()]  # what --overwrite must not delete
    check_output(out_dir, "tune", overwrite, inputs=inputs)
    kept = _kept_evaluations(out_dir, result["fingerprint"], overwrite)
    with tqdm(total=budget, desc=f"tune {scenario.name}", unit="run",
              disable=None if progress else True) as bar:
        tuner = Tuner(scenario, plan, space, cost, out_dir / "tuned.json", result, bar, kept)
        result.update(own_gains=tuner.own, own_gains_inside_bounds=tuner.x_own is not None)
        bar.reset(total=budget + (0 if tuner.x_own is not None else 1))  # + the own gains
        with engine_context(engine, scheduler, workers) as open_engine:
            open_engine.wait_for_workers()  # inputs and cluster checked: now the folder
            claim_output(out_dir, "tune", overwrite, inputs=inputs)
            try:
                best = tuner.run(open_engine, budget, seed)
            except KeyboardInterrupt:
                tuner.write()
                n = len(tuner.evaluations)
                raise Interrupted(f"tune interrupted: {n} of {budget} evaluations kept in "
                                  f"{out_dir / 'tuned.json'} (complete = false); run the same "
                                  "command again to resume from them") from None
    if not math.isfinite(best):
        tuner.write()
        raise CosimError(f"{scenario.source}: every one of the {len(tuner.evaluations)} "
                         f"evaluations failed (first error: {tuner.evaluations[0]['error']}); "
                         f"see {out_dir / 'tuned.json'}")
    result["own_cost"] = result["own_cost"] if math.isfinite(result["own_cost"]) else None
    tuner.write(final=True)
    return result
