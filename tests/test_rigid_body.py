"""The rigid platform in six degrees of freedom (components/physics/rigid_body.py) and the shipped
rigid robots (robots/cogiro.toml, robots/ipanema3.toml): each result against something computed
independently here with numpy and scipy (scipy's rotations, root finder, optimisers and
generalised eigenvalues)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg as sla
from scipy import optimize
from scipy.spatial.transform import Rotation

from components.physics import plant, rotation, tension
from components.physics import rigid_body as rb
from components.physics.params import RobotParams
from orchestrator.cdpr.robot_file import load_robot

REPO = Path(__file__).resolve().parents[1]
HOME = (0.0, 0.0, 2.0)
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def scipy_quat(q):
    """Our (w, x, y, z) as scipy's (x, y, z, w)."""
    return [q[1], q[2], q[3], q[0]]


def cogiro(l0=None):
    robot = load_robot(REPO / "robots/cogiro.toml")
    return rb.params_from_description(robot, l0=[6.0] * 8 if l0 is None else l0)


def home_tensions(p):
    W = rb.structure_matrix(HOME, IDENTITY, p)
    w = [-v for v in rb.gravity_wrench(IDENTITY, p)]
    return W, w, tension.distribute_tensions("qp", W, w, p.t_min, p.t_max)


def cogiro_at_home():
    """CoGiRo with the unstretched lengths that hold it at (0, 0, 2) m with the qp tensions,
    and those tensions."""
    _W, _w, sol = home_tensions(cogiro())
    l_u = rb.unstretched_lengths(HOME, IDENTITY, sol.tensions, cogiro())
    return cogiro(l0=l_u), sol.tensions


# --- independent numpy model of the platform (scipy rotations) ---------------------------
def np_cables(p, x_p, rot):
    """Lengths and unit vectors of the cables, for P at x_p and a scipy Rotation."""
    b = np.array(p.b)
    attach = rot.apply(np.array(p.attachments))
    d = b - np.asarray(x_p) - attach
    L = np.linalg.norm(d, axis=1)
    return L, d / L[:, None], attach


def np_potential(p, x_g, rot, l_u):
    """Gravity + strain energy [J] of the platform with centre of mass x_g."""
    x_p = np.asarray(x_g) - rot.apply(np.array(p.centre_of_mass))
    L, _, _ = np_cables(p, x_p, rot)
    l_u = np.asarray(l_u)
    d = L - l_u   # log1p keeps the small difference below accurate
    strain = np.where(d > 0.0, p.es * (d - l_u * np.log1p(d / l_u)), 0.0)
    return p.mass * p.gravity * x_g[2] + strain.sum()


def np_residual(p, x_p, rot, l_u, f_ext):
    """Force and moment about P [N, N m] on the platform at rest."""
    L, u, attach = np_cables(p, x_p, rot)
    t = np.maximum(0.0, p.es * (L - np.asarray(l_u)) / L)
    weight = np.array([0.0, 0.0, -p.mass * p.gravity]) + np.asarray(f_ext)
    force = (t[:, None] * u).sum(axis=0) + weight
    moment = (t[:, None] * np.cross(attach, u)).sum(axis=0) + np.cross(
        rot.apply(np.array(p.centre_of_mass)), weight)
    return np.concatenate([force, moment])


# --- the robot files -----------------------------------------------------------------------
def test_the_shipped_rigid_robots_load_with_the_published_data():
    cg = load_robot(REPO / "robots/cogiro.toml")
    assert (cg.model, cg.n_cables, cg.mass) == ("rigid", 8, 91.058)
    assert cg.centre_of_mass == (-0.034, -0.013, 0.264)
    assert cg.inertia[0] == (36.598, -0.453, 3.012) and cg.inertia[2][2] == 25.439
    assert {(c.t_min, c.t_max) for c in cg.cables} == {(100.0, 5000.0)}
    assert [c.ea for c in cg.cables] == pytest.approx([100e9 * 8.2051e-6] * 8)
    assert cg.cables[0].exit_point == (-7.1775, -5.4361, 5.3911)
    assert cg.cables[7].attachment == (-0.5045, -0.3463, 0.9976)
    assert "17 GPa" in cg.source and "120 GPa" in cg.source
    assert cg.pose("home") == (0.0, 0.0, 2.0, 0.0, 0.0, 0.0)
    ip = load_robot(REPO / "robots/ipanema3.toml")
    assert (ip.model, ip.n_cables, ip.mass) == ("rigid", 8, 30.0)
    assert "cdpyr" in ip.source
    # crossed cables: a cable from the top of the frame holds the bottom of the platform
    assert all((c.exit_point[2] > 1.0) == (c.attachment[2] < 0.0) for c in ip.cables)
    for robot in (cg, ip):
        assert rb.params_from_description(robot, l0=[5.0] * 8).problems() == []


# --- the structure matrix ------------------------------------------------------------------
def test_the_structure_matrix_is_minus_the_length_jacobian_at_a_rotated_pose():
    p = cogiro()
    x = np.array([0.3, -0.2, 2.1])
    rot = Rotation.from_rotvec([0.3, -0.4, 0.5])
    W = np.array(rb.structure_matrix(x, scipy_quat_inv(rot), p))
    W_matrix = np.array(rb.structure_matrix(x, rot.as_matrix(), p))
    np.testing.assert_allclose(W_matrix, W, atol=1e-14)
    h = 1e-6
    jac = np.zeros((8, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        lengths = []
        for sign in (1.0, -1.0):
            moved = Rotation.from_rotvec(sign * e[3:]) * rot   # a rotation in world axes
            lengths.append(np_cables(p, x + sign * e[:3], moved)[0])
        jac[:, j] = (lengths[0] - lengths[1]) / (2 * h)
    np.testing.assert_allclose(W, -jac.T, atol=1e-8)
    # the known pitfall, R (a_i x u_i), is not the structure matrix at this pose
    _, u, _ = np_cables(p, x, rot)
    wrong = rot.apply(np.cross(np.array(p.attachments), u)).T
    assert np.abs(wrong - W[3:]).max() > 0.1


def scipy_quat_inv(rot):
    """scipy's (x, y, z, w) as our (w, x, y, z)."""
    x, y, z, w = rot.as_quat()
    return (w, x, y, z)


def test_quaternions_agree_with_scipy():
    rot = Rotation.from_euler("ZYX", [0.7, -0.3, 0.2])   # yaw, pitch, roll: Rz Ry Rx
    q = rotation.from_roll_pitch_yaw(0.2, -0.3, 0.7)
    np.testing.assert_allclose(rotation.matrix(q), rot.as_matrix(), atol=1e-15)
    np.testing.assert_allclose(rotation.matrix([2.0 * c for c in q]), rot.as_matrix(), atol=1e-15)
    v = [0.1, -0.5, 0.3]
    np.testing.assert_allclose(rotation.matrix(rotation.from_rotation_vector(v)),
                               Rotation.from_rotvec(v).as_matrix(), atol=1e-15)


# --- parameters ----------------------------------------------------------------------------
def test_problems_lists_every_bad_value():
    good = cogiro()
    bad = rb.RigidBodyParams(
        b=good.b[:5], attachments=[good.attachments[0], [math.nan, 0, 0], *good.attachments[2:5]],
        mass=-1.0, inertia=[[1, 0, 0], [0, -2, 0], [0, 0, 1]], centre_of_mass=[0, math.inf, 0],
        es=0.0, damping=-1.0, r=0.0, winch_inertia=[1, 1, 1, 1, 0], friction=-1.0, l0=1.0,
        t_min=10.0, t_max=5.0)
    text = "\n".join(bad.problems())
    for fragment in ("5 cables", "mass = -1.0", "es = 0.0", "damping = -1.0", "r[1] = 0.0",
                     "winch_inertia[5] = 0.0", "friction[3] = -1.0", "[t_min, t_max][2]",
                     "attachment a_2", "centre_of_mass", "not positive definite"):
        assert fragment in text, fragment
    skew = rb.RigidBodyParams(b=good.b, attachments=good.attachments, mass=1.0,
                              inertia=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], l0=1.0)
    assert [m for m in skew.problems() if "inertia" in m] == [
        "inertia = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]] kg.m2 is not symmetric"]
    with pytest.raises(ValueError, match="attachments must have one row per cable"):
        rb.RigidBodyParams(b=good.b, attachments=good.attachments[:7], mass=1.0,
                           inertia=good.inertia)


# --- the tension distribution on W (6 x 8) ------------------------------------------------
def test_qp_tensions_hold_cogiro_at_home_within_its_bounds_as_scipy_finds():
    p = cogiro()
    W, w, sol = home_tensions(p)
    t = np.array(sol.tensions)
    assert sol.feasible and np.all(t >= 100.0 - 1e-9) and np.all(t <= 5000.0 + 1e-9)
    np.testing.assert_allclose(np.array(W) @ t, w, atol=1e-8)
    # cables that pull with t hold the platform at rest in the numpy model (force, moment about P)
    L, _, _ = np_cables(p, HOME, Rotation.identity())
    held = np_residual(p, HOME, Rotation.identity(), L * (1.0 - t / p.es), [0.0, 0.0, 0.0])
    assert np.abs(held).max() < 1e-7
    # in kN and kN.m (SLSQP needs a well-scaled problem)
    Wa, wk = np.array(W), np.array(w) / 1000.0
    ref = optimize.minimize(lambda x: x @ x, np.full(8, 0.5), jac=lambda x: 2 * x,
                            constraints=[{"type": "eq", "fun": lambda x: Wa @ x - wk,
                                          "jac": lambda x: Wa}],
                            bounds=[(0.1, 5.0)] * 8, method="SLSQP",
                            options={"ftol": 1e-15, "maxiter": 500})
    assert ref.success
    np.testing.assert_allclose(t, 1000.0 * ref.x, atol=1e-4)
    margin = tension.tension_margin(W, w, p.t_min, p.t_max)
    # max s: W t = w, 100 + s <= t <= 5000 - s, as scipy's LP
    c = np.zeros(9)
    c[8] = -1.0
    a_eq = np.hstack([np.array(W), np.zeros((6, 1))])
    a_ub = np.vstack([np.hstack([-np.eye(8), np.ones((8, 1))]),
                      np.hstack([np.eye(8), np.ones((8, 1))])])
    b_ub = np.concatenate([np.full(8, -100.0), np.full(8, 5000.0)])
    lp = optimize.linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=w,
                          bounds=[(None, None)] * 9, method="highs")
    assert margin.margin == pytest.approx(-lp.fun, abs=1e-6)
    print(f"CoGiRo at {HOME}: qp tensions {np.round(t, 3).tolist()} N, margin {margin.margin:.3f} N")


# --- dynamics ------------------------------------------------------------------------------
def test_a_point_platform_reproduces_the_point_mass_plant():
    """Every attachment at the centre of mass, a tiny inertia: the translation, the tensions
    (damping included) and the winches are the point-mass plant's."""
    b = [(2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5), (2.0, 2.0, 3.5),
         (-2.0, 2.0, 3.0), (0.0, -2.5, 3.2)]
    common = dict(mass=20.0, es=3e4, damping=40.0, r=[0.05, 0.06, 0.05, 0.04, 0.05, 0.05],
                  friction=[1e-3, 2e-3, 1e-3, 1e-3, 1e-3, 1e-3], l0=[3.3, 3.4, 3.2, 3.5, 3.0, 3.1])
    point = RobotParams(b=b, inertia=[1e-3, 2e-3, 1e-3, 1e-3, 1e-3, 1e-3], **common)
    rigid = rb.RigidBodyParams(b=b, attachments=[(0.0, 0.0, 0.0)] * 6,
                               inertia=[[1e-6, 0, 0], [0, 1e-6, 0], [0, 0, 1e-6]],
                               winch_inertia=[1e-3, 2e-3, 1e-3, 1e-3, 1e-3, 1e-3], **common)
    y_point = [0.1, -0.2, 0.4, 0.05, -0.02, 0.1, 0.1, -0.2, 0.3, 0.0, 0.1, -0.1,
               0.5, -0.5, 0.2, 0.1, 0.0, 0.3]
    quat = rotation.from_rotation_vector((0.2, -0.1, 0.4))
    y_rigid = [*y_point[:6], *quat, 0.3, -0.2, 0.1, *y_point[6:]]
    u = [0.5, 0.4, 0.6, 0.3, 0.5, 0.5, 1.0, -2.0, 0.5]
    dy_point, tau_point = plant.plant_rhs(0.0, y_point, u, point)
    dy_rigid, tau_rigid = rb.rigid_rhs(0.0, y_rigid, [*u, 0.0, 0.0, 0.0], rigid)
    assert any(tau_point) and tau_rigid == pytest.approx(tau_point, rel=1e-13, abs=1e-12)
    assert dy_rigid[:6] == pytest.approx(dy_point[:6], rel=1e-13, abs=1e-12)
    assert dy_rigid[13:] == pytest.approx(dy_point[6:], rel=1e-13, abs=1e-12)
    a = plant.integrate(plant.plant_rhs, 0.0, y_point, 0.05, u, point, 1e-4)
    c = rb.advance(y_rigid, 0.0, 0.05, [*u, 0.0, 0.0, 0.0], rigid, 1e-4)
    assert c[:6] == pytest.approx(a[:6], abs=1e-9)
    assert c[13:] == pytest.approx(a[6:], abs=1e-9)


def test_cable_damping_acts_on_the_rate_of_each_cable_length():
    """tau(damped) - tau(undamped) = c (dL/dt - dl_u/dt), dL/dt by finite differences of the
    lengths along the platform's motion (translation and rotation)."""
    base, _ = cogiro_at_home()
    p0 = rb.RigidBodyParams(**{**_fields(base), "damping": 0.0})
    p1 = rb.RigidBodyParams(**{**_fields(base), "damping": 500.0})
    v, omega_b, qd = (0.02, -0.01, 0.03), (0.05, -0.08, 0.1), [0.1 * k for k in range(8)]
    quat = rotation.from_rotation_vector((2e-4, 3e-4, -1e-4))
    y = rb.state_from_pose(rb.Pose(HOME, quat), [0.0] * 8, p0, qd=qd, velocity=v, omega=omega_b)
    u = [0.0] * 14
    diff = np.array(rb.rigid_rhs(0, y, u, p1)[1]) - np.array(rb.rigid_rhs(0, y, u, p0)[1])
    h = 1e-6
    lengths = []
    for sign in (1.0, -1.0):
        x_g = np.array(y[0:3]) + sign * h * np.array(v)
        q = rotation.multiply(quat, rotation.from_rotation_vector([sign * h * w for w in omega_b]))
        pose = rb.pose_of_state([*x_g, 0, 0, 0, *q], p0)
        lengths.append(np.array(rb.cable_lengths(pose.position, pose.quaternion, p0)))
    rate = (lengths[0] - lengths[1]) / (2 * h)
    lu_rate = -np.array(p0.r) * np.array(qd)
    np.testing.assert_allclose(diff, 500.0 * (rate - lu_rate), rtol=1e-6, atol=1e-6)


def _fields(p):
    names = ("b", "attachments", "mass", "inertia", "centre_of_mass", "gravity", "es", "damping",
             "r", "winch_inertia", "friction", "l0", "q0", "t_min", "t_max")
    return {k: getattr(p, k) for k in names}


def test_energy_is_conserved_without_damping_at_fixed_winches():
    held, _ = cogiro_at_home()
    # fixed winches: an inertia so large that the cables cannot turn them
    p = rb.RigidBodyParams(**{**_fields(held), "winch_inertia": 1e30})
    y = rb.state_from_pose(rb.Pose((0.0003, -0.0002, 2.0001),
                                   rotation.from_rotation_vector((2e-4, -1e-4, 3e-4))),
                           [0.0] * 8, p, velocity=(0.01, 0.0, -0.01), omega=(0.02, 0.01, -0.03))
    u = [0.0] * 14
    e0 = rb.mechanical_energy(y, [0.0] * 8, (0, 0, 0), p)
    e_rest = rb.mechanical_energy(rb.state_from_pose(rb.Pose(HOME, IDENTITY), [0.0] * 8, p),
                                  [0.0] * 8, (0, 0, 0), p)
    drifts, norms, taut = [], [], True
    for k in range(200):
        y = rb.advance(y, 0.005 * k, 0.005, u, p, 1e-4)
        taut &= min(rb.rigid_rhs(0, y, u, p)[1]) > 0.0
        drifts.append(rb.mechanical_energy(y, [0.0] * 8, (0, 0, 0), p) - e0)
        norms.append(math.fsum(c * c for c in y[6:10]))
    oscillation = e0 - e_rest
    assert taut and oscillation > 1e-3
    drift = max(abs(d) for d in drifts) / oscillation
    print(f"energy of the oscillation {oscillation:.4f} J, largest drift over 1 s {drift:.2e} "
          "of it")
    assert drift < 1e-6
    assert max(abs(n - 1.0) for n in norms) < 1e-14


def test_the_static_equilibrium_agrees_with_scipy_under_an_extra_payload():
    p, _tensions = cogiro_at_home()
    l_u = [p.l0[i] for i in range(8)]
    # without load: the home pose itself, from a start a millimetre and a milliradian off
    start = rb.Pose((0.001, -0.001, 2.001), rotation.from_rotation_vector((0.001, 0.0, -0.001)))
    pose = rb.static_equilibrium(l_u, p, start)
    np.testing.assert_allclose(pose.position, HOME, atol=1e-9)
    np.testing.assert_allclose(rotation.matrix(pose.quaternion), np.eye(3), atol=1e-9)
    # 100 kg more at the centre of mass
    load = (0.0, 0.0, -100.0 * p.gravity)
    pose = rb.static_equilibrium(l_u, p, rb.Pose(HOME, IDENTITY), f_ext=load)

    def residual(z):
        return np_residual(p, z[:3], Rotation.from_rotvec(z[3:]), l_u, load)

    ref = optimize.root(residual, np.array([*HOME, 0.0, 0.0, 0.0]), method="hybr", tol=1e-14)
    assert ref.success and np.abs(residual(ref.x)).max() < 1e-6
    np.testing.assert_allclose(pose.position, ref.x[:3], atol=1e-10)
    angle = (Rotation.from_quat(scipy_quat(pose.quaternion)) *
             Rotation.from_rotvec(ref.x[3:]).inv()).magnitude()
    assert angle < 1e-10
    print(f"100 kg at the centre of mass: P moves {np.subtract(pose.position, HOME).tolist()} m, "
          f"rotates {Rotation.from_quat(scipy_quat(pose.quaternion)).as_rotvec().tolist()} rad")


def test_small_motion_frequencies_are_those_of_the_stiffness_and_mass_matrices():
    held, _ = cogiro_at_home()
    p = rb.RigidBodyParams(**{**_fields(held), "winch_inertia": 1e30})  # winches held
    l_u = list(p.l0)
    rest = rb.state_from_pose(rb.Pose(HOME, IDENTITY), [0.0] * 8, p)
    x_g0, q0 = np.array(rest[0:3]), rest[6:10]
    rot0 = Rotation.from_quat(scipy_quat(q0))
    # K: the Hessian of the potential energy in (x_G, theta), R = R0 exp([theta]) (platform axes),
    # by central differences of the numpy model; M = diag(m, m, m, I_G).
    def energy(z):
        return np_potential(p, x_g0 + z[:3], rot0 * Rotation.from_rotvec(z[3:]), l_u)
    h = 1e-4
    K = np.zeros((6, 6))
    for i in range(6):
        for j in range(6):
            ei, ej = np.eye(6)[i] * h, np.eye(6)[j] * h
            K[i, j] = (energy(ei + ej) - energy(ei - ej) - energy(-ei + ej) + energy(-ei - ej)) / (4 * h * h)
    K = 0.5 * (K + K.T)
    M = sla.block_diag(p.mass * np.eye(3), np.array(p.inertia))
    omega_km = np.sqrt(sla.eigh(K, M, eigvals_only=True))
    # The numerically linearised right-hand side in the same coordinates (z, z').
    def tangent_rhs(s):
        quat = rotation.multiply(q0, rotation.from_rotation_vector(s[3:6]))
        y = [*(x_g0 + s[:3]), *s[6:9], *quat, *s[9:12], *([0.0] * 16)]
        dy, _ = rb.rigid_rhs(0.0, y, [0.0] * 14, p)
        return np.array([*dy[0:3], *s[9:12], *dy[3:6], *dy[10:13]])
    A = np.zeros((12, 12))
    for j in range(12):
        e = np.eye(12)[j] * 1e-7
        A[:, j] = (tangent_rhs(e) - tangent_rhs(-e)) / 2e-7
    eig = np.linalg.eigvals(A)
    omega_rhs = np.sort(np.abs(eig.imag[eig.imag > 0]))
    assert np.abs(eig.real).max() < 1e-3 * omega_rhs.max()
    np.testing.assert_allclose(omega_rhs, omega_km, rtol=1e-6)
    print("CoGiRo at home, natural frequencies [Hz]:", np.round(omega_km / (2 * np.pi), 3).tolist())
