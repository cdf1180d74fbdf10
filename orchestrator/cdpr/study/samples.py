"""The samples a study stands for: the random draws, the values of each sample, digests.

The study file itself is read by :mod:`..schema`. Sample ``k`` of a study with G grid points
and D random draws is grid point ``k // D`` with draw ``k % D``. Draw ``d`` comes from
``numpy.random.default_rng([seed, d])``, in the order of the expanded ``[[vary]]`` entries, so
it does not depend on how many samples are run, and every scenario sees the same draws
(common random numbers). Model mismatch: a draw for ``plant.*`` goes to ``[parameters.plant]``
only; the reference FMU keeps its nominal model.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np

from ..schema import Study, Vary


def draw(study: Study, d: int) -> list[float]:
    """The random numbers of draw ``d``: one per random :class:`Vary`, in order.

    Uniform: U(-a, a); normal: N(0, a), with a the entry's spread. Independent of how many
    draws the study runs.
    """
    rng = np.random.default_rng([study.seed, d])
    out = []
    for v in study.random_vary:
        out.append(float(rng.uniform(-v.spread, v.spread)) if v.draw == "uniform"
                   else float(rng.normal(0.0, v.spread)))
    return out


def apply(v: Vary, nominal, number: float):
    """The value of ``v`` for the random ``number`` (a draw) around ``nominal``.

    ``nominal`` is a float, or a tuple of N (one per winch of the FMUs' robot) for the
    controller gains.
    """
    if isinstance(nominal, tuple):
        return tuple(apply(v, n, number) for n in nominal)
    return nominal * (1.0 + number) if v.relative else nominal + number


def sample_values(study: Study, k: int, nominal: dict) -> dict:
    """Column -> value of sample ``k`` (``nominal``: column -> nominal value of the scenario)."""
    grid = study.grid_points()
    g, d = divmod(k, study.samples)
    if g >= len(grid):
        raise IndexError(f"sample {k} of a study of {study.n_samples()} samples")
    out = {v.column: value for v, value in zip(study.grid_vary, grid[g])}
    for v, number in zip(study.random_vary, draw(study, d)):
        out[v.column] = apply(v, nominal[v.column], number)
    return out


def canonical_digest(obj) -> str:
    """SHA-256 of an object's canonical JSON."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()
