"""What the winch encoders report: quantized angles and noisy speeds (docs/estimator.md).

q_m = round(q / c) c + n_q and qd_m = qd + n_qd, with c = 2 pi / counts the encoder's count
(no quantization when counts = 0) and n_q, n_qd white Gaussian noise of standard deviations
``q_noise`` and ``qd_noise``. The noise is a function of (seed, sample index, channel) only
(a SplitMix64 counter-based generator and the Box-Muller transform), so that a run is
reproducible, an FMU state needs no generator state, and a restored state replays the same
noise. Everything runs on plain floats.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

_MASK = (1 << 64) - 1


@dataclass(frozen=True)
class SensingParams:
    """Encoder resolution and measurement noise.

    Attributes
    ----------
    counts : int
        Encoder counts per revolution (0: the angle is not quantized).
    q_noise : float
        Standard deviation of the white noise on the measured angle [rad].
    qd_noise : float
        Standard deviation of the white noise on the measured speed [rad/s].
    seed : int
        Seed of the noise.
    """

    counts: int = 0
    q_noise: float = 0.0
    qd_noise: float = 0.0
    seed: int = 0

    @property
    def ideal(self) -> bool:
        """Whether the measurement is the true value."""
        return self.counts == 0 and self.q_noise == 0.0 and self.qd_noise == 0.0

    def problems(self) -> list[str]:
        """Every setting out of range, each naming the parameter, its value and the range."""
        out = []
        if self.counts < 0:
            out.append(f"encoder_counts = {self.counts!r} is out of range: must be >= 0 (0: "
                       "no quantization)")
        for name, unit in (("q_noise", "rad"), ("qd_noise", "rad/s")):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                out.append(f"{name} = {value!r} {unit} is out of range: must be finite and >= 0")
        return out


def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


def _uniform(seed: int, index: int, channel: int) -> float:
    """A uniform number in (0, 1) determined by (seed, index, channel)."""
    x = _splitmix64(_splitmix64(_splitmix64(seed & _MASK) ^ index) ^ channel)
    return ((x >> 11) + 0.5) / 9007199254740992.0  # 2^53


def gaussian(seed: int, index: int, channel: int) -> float:
    """A standard normal number determined by (seed, index, channel) (Box-Muller)."""
    u1, u2 = _uniform(seed, index, 2 * channel), _uniform(seed, index, 2 * channel + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def measured_winches(q, qd, s: SensingParams, index: int) -> tuple[tuple, tuple]:
    """The encoder's angles [rad] and speeds [rad/s] at sample ``index``.

    Parameters
    ----------
    q, qd : sequence of N floats
        True winch angles [rad] and speeds [rad/s]. Winch i's angle draws noise channel i and
        its speed channel N + i.
    s : SensingParams
        Resolution and noise.
    index : int
        Number of the sample (the communication point), which selects the noise.
    """
    if s.ideal:
        return tuple(q), tuple(qd)
    count = 2.0 * math.pi / s.counts if s.counts else 0.0
    q_m, qd_m = [], []
    n = len(q)
    for i in range(n):
        angle = round(q[i] / count) * count if count else q[i]
        if s.q_noise:
            angle += s.q_noise * gaussian(s.seed, index, i)
        q_m.append(angle)
        qd_m.append(qd[i] + s.qd_noise * gaussian(s.seed, index, n + i) if s.qd_noise else qd[i])
    return tuple(q_m), tuple(qd_m)
