"""Results as named arrays, read from and written to CSV, the paper's error metrics and the
integral of the squared winch error (a tuning cost)."""
from __future__ import annotations

import csv
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Results:
    """Time series by column name (``time`` plus ``instance.variable``).

    Attributes
    ----------
    columns : dict
        Name -> 1-D array, all of one length.
    """

    columns: dict

    @property
    def time(self) -> np.ndarray:
        return self.columns["time"]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.time)

    def vector(self, inst: str, name: str) -> np.ndarray:
        """Columns ``inst.name[1..3]`` (a 3-vector's coordinates) stacked as an (N, 3) array."""
        return np.column_stack([self.columns[f"{inst}.{name}[{i}]"] for i in (1, 2, 3)])

    def per_cable(self, inst: str, name: str) -> np.ndarray:
        """Columns ``inst.name[1]``, ``inst.name[2]``, ... (as many as were recorded, one per
        cable) stacked as an (N, n_cables) array."""
        out, i = [], 1
        while f"{inst}.{name}[{i}]" in self.columns:
            out.append(self.columns[f"{inst}.{name}[{i}]"])
            i += 1
        if not out:
            raise KeyError(f"{inst}.{name}[1]")
        return np.column_stack(out)

    @classmethod
    def from_csv(cls, path) -> "Results":
        """Read a CSV written by :class:`~orchestrator.observers.CsvRecorder` (or :meth:`to_csv`)."""
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader)
            rows = [r for r in reader if len(r) == len(header)]
        data = np.array(rows, dtype=float).reshape(len(rows), len(header))
        return cls({name: data[:, i].copy() for i, name in enumerate(header)})

    def to_csv(self, path) -> None:
        """Write all columns, full precision."""
        names = list(self.columns)
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(names)
            for row in zip(*(self.columns[n] for n in names)):
                w.writerow([repr(float(v)) for v in row])


def position_error(results: Results) -> np.ndarray:
    """delta p = x_rg - x_EE [m] at every recorded communication point, shape (N, 3)."""
    return results.vector("reference", "x_rg") - results.vector("plant", "x")


def error_metrics(results: Results) -> dict:
    """RMS of ||delta p||, RMS of delta z and max ||delta p||, in mm (paper Fig. 4)."""
    dp = position_error(results)
    norm = np.linalg.norm(dp, axis=1)
    return {"rms_norm_mm": float(np.sqrt(np.mean(norm ** 2)) * 1e3),
            "rms_z_mm": float(np.sqrt(np.mean(dp[:, 2] ** 2)) * 1e3),
            "max_norm_mm": float(np.max(norm) * 1e3),
            "samples": int(len(norm))}


def integral_squared_winch_error(results: Results) -> float:
    """∫ Σ_i (q_ref,i − q_i)² dt [rad²·s], trapezoidal over the recorded communication points."""
    e = results.per_cable("reference", "q_ref") - results.per_cable("plant", "q")
    trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy < 2 has trapz only
    return float(trapezoid(np.sum(e ** 2, axis=1), results.time))
