"""Parameter sets of the CDPR physics, all in SI units, held as plain floats and tuples.

The defaults are those of the paper (Baklouti, Caro, Courteille, ROMANSY 2018, §3) and, for the
actuator data that the paper does not give, those of docs/model.md ("Actuator data"). The
physics runs on Python floats: it imports nothing outside the standard library, so that an FMU
runs on a bare interpreter, and numpy's per-call overhead would dominate on three-element
vectors anyway. Any sequence of numbers (a list, a tuple, a numpy array) is accepted where a
vector is expected; it is stored as a tuple of floats.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: Cable exit points b_i [m], one row per cable (paper §3).
DEFAULT_EXIT_POINTS = ((2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5))
DEFAULT_MASS = 20.0  # kg
DEFAULT_GRAVITY = 9.81  # m/s^2, acting along -z
DEFAULT_YOUNG_MODULUS = 70e9  # Pa
DEFAULT_CABLE_DIAMETER = 1e-3  # m
DEFAULT_DRUM_RADIUS = 0.05  # m/rad, cable length per winch radian
DEFAULT_WINCH_INERTIA = 1e-3  # kg m^2
DEFAULT_VISCOUS_FRICTION = 1e-3  # N m s/rad
DEFAULT_CABLE_DAMPING = 0.0  # N s/m, Kelvin-Voigt

#: Paper's PID gains (Kp [N m/rad], Ki [N m/(rad s)], Kd [N m s/rad]) per reference model.
PAPER_GAINS = {
    "rigid": (3.0, 1.5, 1.5),
    "elasto_static": (0.53, 0.2, 0.18),
    "elasto_dynamic": (0.33, 0.16, 0.15),
}

#: Helix of paper eq. 10 (docs/model.md): polynomial coefficients a_0..a_5 [rad].
DEFAULT_HELIX_COEFFICIENTS = (0.0, 0.0, 0.0, 40.0 * math.pi, -60.0 * math.pi, 24.0 * math.pi)


class ParameterError(ValueError):
    """A physical parameter is outside its allowed range, or has the wrong shape.

    The message names the parameter, its value and the allowed range.
    """


def cable_stiffness_product(young_modulus: float, diameter: float) -> float:
    """Axial rigidity ES [N] of a round cable of modulus E [Pa] and diameter d [m]."""
    return young_modulus * math.pi * (0.5 * diameter) ** 2


def vector(value, n: int = 3, name: str = "value") -> tuple[float, ...]:
    """``value`` as a tuple of ``n`` floats; a single number is repeated ``n`` times."""
    try:
        return (float(value),) * n
    except TypeError:
        pass
    out = tuple(float(v) for v in value)
    if len(out) != n:
        raise ParameterError(f"{name} must have {n} elements, got {len(out)}")
    return out


def all_finite(values) -> bool:
    """Whether every value is finite: their sum is (a NaN or an infinity makes it NaN or
    infinite; finite values sum to infinity only past 1e307, which counts as not finite)."""
    return math.isfinite(sum(values))


@dataclass(frozen=True)
class RobotParams:
    """Mechanical data of a CDPR with a point-mass end-effector on N >= 3 cables.

    The number of cables N is the number of exit points; every per-cable vector has N
    elements (a single number is repeated N times). All cables share one material (``es``,
    ``damping``).

    Attributes
    ----------
    b : tuple of N tuples of 3 floats
        Cable exit points [m], row i is b_i.
    mass : float
        End-effector mass m [kg].
    gravity : float
        Gravity acceleration g [m/s^2], acting along -z.
    es : float
        Axial rigidity ES of each cable [N].
    r : tuple of N floats
        Drum radius including gear, cable length per winch radian [m/rad].
    inertia : tuple of N floats
        Winch inertia J [kg m^2].
    friction : tuple of N floats
        Viscous winch friction f_v [N m s/rad].
    damping : float
        Kelvin-Voigt cable damping c [N s/m] (0 in the paper).
    l0 : tuple of N floats
        Unstretched cable length at q = q0 [m] (paper eq. 1).
    q0 : tuple of N floats
        Winch angle offset [rad] (paper eq. 1); 0 after homing.
    t_min, t_max : tuple of N floats
        Tension bounds [N] a tension distribution keeps to (default 0 and inf); the plant's
        cables ignore them (a cable pulls what its stretch gives).
    """

    b: tuple = DEFAULT_EXIT_POINTS
    mass: float = DEFAULT_MASS
    gravity: float = DEFAULT_GRAVITY
    es: float = cable_stiffness_product(DEFAULT_YOUNG_MODULUS, DEFAULT_CABLE_DIAMETER)
    r: tuple = DEFAULT_DRUM_RADIUS
    inertia: tuple = DEFAULT_WINCH_INERTIA
    friction: tuple = DEFAULT_VISCOUS_FRICTION
    damping: float = DEFAULT_CABLE_DAMPING
    l0: tuple = 0.0
    q0: tuple = 0.0
    t_min: tuple = 0.0
    t_max: tuple = math.inf

    def __post_init__(self):
        rows = tuple(self.b)
        if len(rows) < 3:
            raise ParameterError(f"exit points b must have shape (N, 3) with N >= 3 cables, got "
                                 f"{len(rows)} rows")
        object.__setattr__(self, "b", tuple(vector(row, 3, f"exit point b_{i + 1}")
                                            for i, row in enumerate(rows)))
        for name in ("r", "inertia", "friction", "l0", "q0", "t_min", "t_max"):
            object.__setattr__(self, name, vector(getattr(self, name), len(rows), name))
        for name in ("mass", "gravity", "es", "damping"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def n(self) -> int:
        """Number of cables N."""
        return len(self.b)

    @property
    def gravity_wrench(self) -> tuple[float, float, float]:
        """Gravity force w_g = m (0, 0, -g) [N]."""
        return (0.0, 0.0, -self.mass * self.gravity)

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = []
        scalars = {"mass": (self.mass, "kg"), "gravity": (self.gravity, "m/s2"),
                   "es": (self.es, "N")}
        for name, (value, unit) in scalars.items():
            if not math.isfinite(value) or value <= 0.0:
                out.append(f"{name} = {value!r} {unit} is out of range: must be finite and > 0")
        for name, unit, strict in (("r", "m/rad", True), ("inertia", "kg.m2", True),
                                   ("friction", "N.m.s/rad", False), ("l0", "m", True)):
            for i, value in enumerate(getattr(self, name)):
                bad = (value <= 0.0) if strict else (value < 0.0)
                if not math.isfinite(value) or bad:
                    bound = "> 0" if strict else ">= 0"
                    out.append(f"{name}[{i + 1}] = {value!r} {unit} is out of range: "
                               f"must be finite and {bound}")
        if not math.isfinite(self.damping) or self.damping < 0.0:
            out.append(f"damping = {self.damping!r} N.s/m is out of range: must be finite and >= 0")
        if not all_finite(self.q0):
            out.append(f"q0 = {list(self.q0)!r} rad must be finite")
        for i, (low, high) in enumerate(zip(self.t_min, self.t_max)):
            if not (math.isfinite(low) and low >= 0.0 and high >= low and not math.isnan(high)):
                out.append(f"tension bounds [t_min, t_max][{i + 1}] = [{low!r}, {high!r}] N are "
                           "out of range: need 0 <= t_min <= t_max (t_min finite, t_max may be inf)")
        if not all(all_finite(row) for row in self.b):
            out.append(f"exit points b = {[list(row) for row in self.b]!r} m must be finite")
        elif not spans_a_triangle(self.b):
            # Exit points on one line leave the EE pose undetermined (W singular everywhere).
            out.append(f"exit points b = {[list(row) for row in self.b]!r} m are collinear: "
                       "they must span a triangle")
        return out


def spans_a_triangle(points) -> bool:
    """Whether some three of ``points`` (3-vectors) are not on one line (relative tolerance 1e-6)."""
    from .geometry import cross, norm, sub
    first = points[0]
    for j in range(1, len(points)):
        e1 = sub(points[j], first)
        for k in range(j + 1, len(points)):
            e2 = sub(points[k], first)
            scale = max(norm(e1) * norm(e2), 1e-300)
            if norm(cross(e1, e2)) / scale >= 1e-6:
                return True
    return False


@dataclass(frozen=True)
class HelixParams:
    """Circular helix of paper eq. 10.

    x = R cos(t_a) + beta_0, y = R sin(t_a) + beta_1, z = p_t t_a + beta_2, with
    t_a = sum_k a_k s^k and s = t / t_sim clamped to [0, 1].

    Attributes
    ----------
    a : tuple of 6 floats
        Polynomial coefficients a_0 .. a_5 [rad].
    radius : float
        Helix radius R [m].
    pitch : float
        Helix pitch p_t [m/rad].
    centre : tuple of 3 floats
        Constants beta_0, beta_1, beta_2 [m].
    duration : float
        Trajectory duration t_sim [s].
    """

    a: tuple = DEFAULT_HELIX_COEFFICIENTS
    radius: float = 0.5
    pitch: float = 0.1
    centre: tuple = (0.5, -1.0, 0.25)
    duration: float = 15.0

    def __post_init__(self):
        object.__setattr__(self, "a", vector(self.a, 6, "a"))
        object.__setattr__(self, "centre", vector(self.centre, 3, "centre"))
        for name in ("radius", "pitch", "duration"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = []
        if not math.isfinite(self.duration) or self.duration <= 0.0:
            out.append(f"t_sim = {self.duration!r} s is out of range: must be finite and > 0")
        if not math.isfinite(self.radius) or self.radius < 0.0:
            out.append(f"R = {self.radius!r} m is out of range: must be finite and >= 0")
        if not math.isfinite(self.pitch):
            out.append(f"p_t = {self.pitch!r} m/rad must be finite")
        if not all_finite(self.a):
            out.append(f"a = {list(self.a)!r} rad must be finite")
        if not all_finite(self.centre):
            out.append(f"beta = {list(self.centre)!r} m must be finite")
        return out


@dataclass(frozen=True)
class PidGains:
    """Diagonal PID gains, one entry per winch (a single number is used for all N).

    N is the length of the first of kp, ki, kd, limit given as a sequence (3 when all are
    single numbers); the others must have as many elements.

    Attributes
    ----------
    kp : tuple of N floats
        Proportional gain [N m/rad].
    ki : tuple of N floats
        Integral gain [N m/(rad s)].
    kd : tuple of N floats
        Derivative gain [N m s/rad].
    limit : tuple of N floats
        Torque limit |zeta_m| <= limit [N m]; ``inf`` disables it.
    """

    kp: tuple = PAPER_GAINS["rigid"][0]
    ki: tuple = PAPER_GAINS["rigid"][1]
    kd: tuple = PAPER_GAINS["rigid"][2]
    limit: tuple = math.inf

    def __post_init__(self):
        names = ("kp", "ki", "kd", "limit")
        sizes = [len(v) for v in (getattr(self, k) for k in names) if hasattr(v, "__len__")]
        n = sizes[0] if sizes else 3
        for name in names:
            object.__setattr__(self, name, vector(getattr(self, name), n, name))

    @property
    def n(self) -> int:
        """Number of winches N."""
        return len(self.kp)

    def problems(self) -> list[str]:
        """List every gain that is out of range; empty when all are valid."""
        out = []
        for name in ("kp", "ki", "kd"):
            for i, value in enumerate(getattr(self, name)):
                if not math.isfinite(value) or value < 0.0:
                    out.append(f"{name}[{i + 1}] = {value!r} is out of range: must be finite and >= 0")
        for i, value in enumerate(self.limit):
            if math.isnan(value) or value <= 0.0:
                out.append(f"zeta_max[{i + 1}] = {value!r} N.m is out of range: must be > 0")
        return out
