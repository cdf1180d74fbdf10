"""Parameter sets of the CDPR physics, all in SI units.

The defaults are those of the paper (Baklouti, Caro, Courteille, ROMANSY 2018, §3) and of
the design notes (§1-2) for the actuator data that the paper does not give.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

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


class ParameterError(ValueError):
    """A physical parameter is outside its allowed range.

    The message names the parameter, its value and the allowed range.
    """


def cable_stiffness_product(young_modulus: float, diameter: float) -> float:
    """Axial rigidity ES [N] of a round cable of modulus E [Pa] and diameter d [m]."""
    return young_modulus * np.pi * (0.5 * diameter) ** 2


@dataclass(frozen=True)
class RobotParams:
    """Mechanical data of the 3-cable CDPR with a point-mass end-effector.

    Attributes
    ----------
    b : ndarray, shape (3, 3)
        Cable exit points [m], row i is b_i.
    mass : float
        End-effector mass m [kg].
    gravity : float
        Gravity acceleration g [m/s^2], acting along -z.
    es : float
        Axial rigidity ES of each cable [N].
    r : ndarray, shape (3,)
        Drum radius including gear, cable length per winch radian [m/rad].
    inertia : ndarray, shape (3,)
        Winch inertia J [kg m^2].
    friction : ndarray, shape (3,)
        Viscous winch friction f_v [N m s/rad].
    damping : float
        Kelvin-Voigt cable damping c [N s/m] (0 in the paper).
    l0 : ndarray, shape (3,)
        Unstretched cable length at q = q0 [m] (paper eq. 1).
    q0 : ndarray, shape (3,)
        Winch angle offset [rad] (paper eq. 1); 0 after homing.
    """

    b: np.ndarray = field(default_factory=lambda: np.array(DEFAULT_EXIT_POINTS))
    mass: float = DEFAULT_MASS
    gravity: float = DEFAULT_GRAVITY
    es: float = cable_stiffness_product(DEFAULT_YOUNG_MODULUS, DEFAULT_CABLE_DIAMETER)
    r: np.ndarray = field(default_factory=lambda: np.full(3, DEFAULT_DRUM_RADIUS))
    inertia: np.ndarray = field(default_factory=lambda: np.full(3, DEFAULT_WINCH_INERTIA))
    friction: np.ndarray = field(default_factory=lambda: np.full(3, DEFAULT_VISCOUS_FRICTION))
    damping: float = DEFAULT_CABLE_DAMPING
    l0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q0: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        for name in ("b", "r", "inertia", "friction", "l0", "q0"):
            value = np.array(getattr(self, name), dtype=float)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if self.b.shape != (3, 3):
            raise ParameterError(f"exit points b must have shape (3, 3), got {self.b.shape}")
        # Plain-float copy for the inner loops: numpy's per-call overhead dominates on
        # three-element vectors, so the RK4 right-hand sides run on Python floats.
        object.__setattr__(self, "floats", (
            tuple(tuple(row) for row in self.b.tolist()), float(self.mass), float(self.gravity),
            float(self.es), tuple(self.r.tolist()), tuple(self.inertia.tolist()),
            tuple(self.friction.tolist()), float(self.damping), tuple(self.l0.tolist()),
            tuple(self.q0.tolist())))

    @property
    def gravity_wrench(self) -> np.ndarray:
        """Gravity force w_g = m (0, 0, -g) [N]."""
        return np.array([0.0, 0.0, -self.mass * self.gravity])

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = []
        scalars = {"mass": (self.mass, "kg"), "gravity": (self.gravity, "m/s2"),
                   "es": (self.es, "N")}
        for name, (value, unit) in scalars.items():
            if not np.isfinite(value) or value <= 0.0:
                out.append(f"{name} = {value!r} {unit} is out of range: must be finite and > 0")
        for name, unit, strict in (("r", "m/rad", True), ("inertia", "kg.m2", True),
                                   ("friction", "N.m.s/rad", False), ("l0", "m", True)):
            arr = getattr(self, name)
            for i, value in enumerate(arr):
                bad = (value <= 0.0) if strict else (value < 0.0)
                if not np.isfinite(value) or bad:
                    bound = "> 0" if strict else ">= 0"
                    out.append(f"{name}[{i + 1}] = {float(value)!r} {unit} is out of range: "
                               f"must be finite and {bound}")
        if not np.isfinite(self.damping) or self.damping < 0.0:
            out.append(f"damping = {self.damping!r} N.s/m is out of range: must be finite and >= 0")
        if not np.all(np.isfinite(self.q0)):
            out.append(f"q0 = {self.q0.tolist()!r} rad must be finite")
        if not np.all(np.isfinite(self.b)):
            out.append(f"exit points b = {self.b.tolist()!r} m must be finite")
        else:
            # Three exit points on one line leave the EE pose undetermined (W singular everywhere).
            cross = np.cross(self.b[1] - self.b[0], self.b[2] - self.b[0])
            scale = max(np.linalg.norm(self.b[1] - self.b[0]) * np.linalg.norm(self.b[2] - self.b[0]),
                        1e-300)
            if np.linalg.norm(cross) / scale < 1e-6:
                out.append(f"exit points b = {self.b.tolist()!r} m are collinear: "
                           "they must span a triangle")
        return out


@dataclass(frozen=True)
class HelixParams:
    """Circular helix of paper eq. 10.

    x = R cos(t_a) + beta_0, y = R sin(t_a) + beta_1, z = p_t t_a + beta_2, with
    t_a = sum_k a_k s^k and s = t / t_sim clamped to [0, 1].

    Attributes
    ----------
    a : ndarray, shape (6,)
        Polynomial coefficients a_0 .. a_5 [rad].
    radius : float
        Helix radius R [m].
    pitch : float
        Helix pitch p_t [m/rad].
    centre : ndarray, shape (3,)
        Constants beta_0, beta_1, beta_2 [m].
    duration : float
        Trajectory duration t_sim [s].
    """

    a: np.ndarray = field(default_factory=lambda: np.array(
        [0.0, 0.0, 0.0, 40.0 * np.pi, -60.0 * np.pi, 24.0 * np.pi]))
    radius: float = 0.5
    pitch: float = 0.1
    centre: np.ndarray = field(default_factory=lambda: np.array([0.5, -1.0, 0.25]))
    duration: float = 15.0

    def __post_init__(self):
        for name in ("a", "centre"):
            value = np.array(getattr(self, name), dtype=float)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "floats", (tuple(self.a.tolist()), float(self.radius),
                                            float(self.pitch), tuple(self.centre.tolist()),
                                            float(self.duration)))

    def problems(self) -> list[str]:
        """List every parameter that is out of range; empty when all are valid."""
        out = []
        if not np.isfinite(self.duration) or self.duration <= 0.0:
            out.append(f"t_sim = {self.duration!r} s is out of range: must be finite and > 0")
        if not np.isfinite(self.radius) or self.radius < 0.0:
            out.append(f"R = {self.radius!r} m is out of range: must be finite and >= 0")
        if not np.isfinite(self.pitch):
            out.append(f"p_t = {self.pitch!r} m/rad must be finite")
        if not np.all(np.isfinite(self.a)):
            out.append(f"a = {self.a.tolist()!r} rad must be finite")
        if not np.all(np.isfinite(self.centre)):
            out.append(f"beta = {self.centre.tolist()!r} m must be finite")
        return out


@dataclass(frozen=True)
class PidGains:
    """Diagonal PID gains, one entry per winch.

    Attributes
    ----------
    kp : ndarray, shape (3,)
        Proportional gain [N m/rad].
    ki : ndarray, shape (3,)
        Integral gain [N m/(rad s)].
    kd : ndarray, shape (3,)
        Derivative gain [N m s/rad].
    limit : ndarray, shape (3,)
        Torque limit |zeta_m| <= limit [N m]; ``inf`` disables it.
    """

    kp: np.ndarray = field(default_factory=lambda: np.full(3, PAPER_GAINS["rigid"][0]))
    ki: np.ndarray = field(default_factory=lambda: np.full(3, PAPER_GAINS["rigid"][1]))
    kd: np.ndarray = field(default_factory=lambda: np.full(3, PAPER_GAINS["rigid"][2]))
    limit: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))

    def __post_init__(self):
        for name in ("kp", "ki", "kd", "limit"):
            value = np.array(np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,)))
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    def problems(self) -> list[str]:
        """List every gain that is out of range; empty when all are valid."""
        out = []
        for name in ("kp", "ki", "kd"):
            for i, value in enumerate(getattr(self, name)):
                if not np.isfinite(value) or value < 0.0:
                    out.append(f"{name}[{i + 1}] = {float(value)!r} is out of range: must be finite and >= 0")
        for i, value in enumerate(self.limit):
            if np.isnan(value) or value <= 0.0:
                out.append(f"zeta_max[{i + 1}] = {float(value)!r} N.m is out of range: must be > 0")
        return out
