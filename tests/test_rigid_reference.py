"""The six-DoF path (components/physics/pose_path.py) and the rigid platform's reference models
(components/physics/rigid_reference.py), on CoGiRo (robots/cogiro.toml): each result against
something computed independently here (finite differences, scipy's rotations, a numpy
Newton-Euler model, the rigid plant's forward dynamics and its static equilibrium)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from components.physics import pose_path as pp
from components.physics import rigid_body as rb
from components.physics import rigid_reference as rr
from components.physics import rotation
from components.physics.params import HelixParams, ParameterError
from components.physics.pid import pid_integrate, pid_output
from components.physics.plant import unstretched_length
from components.physics.reference import ReferenceModelError
from orchestrator.cdpr.robot_file import load_robot

REPO = Path(__file__).resolve().parents[1]
HOME = (0.0, 0.0, 2.0)
IDENTITY = (1.0, 0.0, 0.0, 0.0)
#: The path of these tests: CoGiRo's default helix shape (the paper's) started at home, run in
#: 8 s rather than 15 s so that a few seconds of it move the platform briskly.
PATH = pp.starting_at(HOME, HelixParams(duration=8.0))
#: Joint PID of the closed-loop runs (and of the predictor's copy): kp [N m/rad], ki
#: [N m/(rad s)], kd [N m s/rad] on each of CoGiRo's winches (J = 0.03 kg m2 at the motor).
GAINS = (100.0, 50.0, 2.0)
SAMPLES = (0.7, 2.3, 4.1, 5.9)


def cogiro():
    """CoGiRo with q = 0 where the cables are as long as at home (l0 = L(home))."""
    robot = load_robot(REPO / "robots/cogiro.toml")
    lengths = rb.cable_lengths(HOME, IDENTITY, rb.params_from_description(robot, l0=[1.0] * 8))
    return rb.params_from_description(robot, l0=lengths)


def params(method="qp", path=PATH, **options):
    p = cogiro()
    return rr.RigidReferenceParams(p, path, rr.uniform_gains(p.n, *GAINS), method=method,
                                   **options)


def scipy_rotation(quat):
    return Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])


# --- the path ------------------------------------------------------------------------------
@pytest.mark.parametrize("t", SAMPLES)
def test_pose_path_derivatives_match_finite_differences(t):
    h = 1e-5
    s, plus, minus = (pp.pose_path(t + d, PATH) for d in (0.0, h, -h))
    np.testing.assert_allclose((np.array(plus.position) - minus.position) / (2 * h), s.velocity,
                               atol=1e-8)
    np.testing.assert_allclose((np.array(plus.velocity) - minus.velocity) / (2 * h),
                               s.acceleration, atol=1e-7)
    # omega from the rotation between the neighbours (scipy), in world axes.
    turn = scipy_rotation(plus.quaternion) * scipy_rotation(minus.quaternion).inv()
    np.testing.assert_allclose(turn.as_rotvec() / (2 * h), s.omega, atol=1e-8)
    np.testing.assert_allclose((np.array(plus.omega) - minus.omega) / (2 * h), s.alpha,
                               atol=1e-7)
    assert np.linalg.norm(s.omega) > 0.01 and np.linalg.norm(s.alpha) > 0.01  # not trivial
    rpy = scipy_rotation(s.quaternion).as_euler("ZYX")[::-1]
    np.testing.assert_allclose(rpy, s.angles, atol=1e-12)


def test_pose_path_starts_at_the_given_point_at_rest_with_no_rotation():
    s = pp.pose_path(0.0, PATH)
    np.testing.assert_allclose(s.position, HOME, atol=1e-15)
    np.testing.assert_allclose(s.quaternion, IDENTITY, atol=1e-15)
    for field in (s.velocity, s.acceleration, s.omega, s.alpha):
        np.testing.assert_allclose(field, 0.0, atol=1e-15)


def test_pose_path_problems_name_the_amplitude():
    problems = pp.PosePathParams(amplitudes=(0.1, 2.0, float("nan"))).problems()
    assert len(problems) == 2
    assert "pitch = 2.0 rad" in problems[0] and "yaw = nan rad" in problems[1]
    with pytest.raises(ParameterError, match="amplitudes must be 3 numbers"):
        pp.PosePathParams(amplitudes=(0.1, 0.2))


# --- the rigid inverse dynamics ----------------------------------------------------------
def np_accelerations(p, sample, tensions):
    """Independent Newton-Euler with numpy and scipy's rotations: the centre of mass's
    acceleration and the angular acceleration (world axes) under the tensions and gravity."""
    rot = scipy_rotation(sample.quaternion)
    arms = rot.apply(np.array(p.attachments))
    d = np.array(p.b) - np.array(sample.position) - arms
    u = d / np.linalg.norm(d, axis=1)[:, None]
    t = np.array(tensions)
    c_world = rot.apply(p.centre_of_mass)
    force = (t[:, None] * u).sum(axis=0) + [0.0, 0.0, -p.mass * p.gravity]
    moment_g = (t[:, None] * np.cross(arms - c_world, u)).sum(axis=0)
    R = rot.as_matrix()
    inertia = R @ np.array(p.inertia) @ R.T
    omega = np.array(sample.omega)
    alpha = np.linalg.solve(inertia, moment_g - np.cross(omega, inertia @ omega))
    return force / p.mass, alpha, c_world


@pytest.mark.parametrize("method", ["qp", "icf"])
@pytest.mark.parametrize("t", SAMPLES)
def test_feed_forward_tensions_reproduce_the_path_acceleration(t, method):
    rp = params(method)
    p = rp.robot
    ff = rr.feed_forward(t, rp)
    s = ff.pose
    assert all(lo - 1e-9 <= v <= hi + 1e-9 for v, lo, hi in zip(ff.tensions, p.t_min, p.t_max))
    W = np.array(rb.structure_matrix(s.position, s.quaternion, p))
    np.testing.assert_allclose(W @ ff.tensions, ff.wrench, rtol=0, atol=1e-9 * max(ff.tensions))
    # Expected: the path's acceleration of the centre of mass, and its angular acceleration.
    a_g_np, alpha_np, c_world = np_accelerations(p, s, ff.tensions)
    omega = np.array(s.omega)
    a_g = (np.array(s.acceleration) + np.cross(s.alpha, c_world)
           + np.cross(omega, np.cross(omega, c_world)))
    scale = np.linalg.norm(a_g) + p.gravity
    assert np.linalg.norm(a_g_np - a_g) < 1e-9 * scale
    assert np.linalg.norm(alpha_np - s.alpha) < 1e-9 * (np.linalg.norm(s.alpha) + 1.0)
    # The rigid plant's forward dynamics, driven by the same tensions (the winches set to the
    # elasto-static unstretched lengths, which pull with exactly them at this pose).
    assert p.damping == 0.0
    R = scipy_rotation(s.quaternion).as_matrix()
    y = [*(np.array(s.position) + c_world), *(np.array(s.velocity) + np.cross(omega, c_world)),
         *s.quaternion, *(R.T @ omega), *rr.elasto_static_reference(ff, p)[0], *[0.0] * p.n]
    dy, tau = rb.rigid_rhs(t, y, [0.0] * (p.n + 6), p)
    np.testing.assert_allclose(tau, ff.tensions, rtol=1e-9)
    assert np.linalg.norm(np.array(dy[3:6]) - a_g) < 1e-9 * scale
    alpha_plant = R @ dy[10:13]
    assert np.linalg.norm(alpha_plant - s.alpha) < 1e-9 * (np.linalg.norm(s.alpha) + 1.0)


@pytest.mark.parametrize("t", SAMPLES[:2])
def test_reference_rates_match_finite_differences(t):
    rp, h = params("icf"), 1e-4
    p = rp.robot
    ff, plus, minus = (rr.feed_forward(t + d, rp) for d in (0.0, h, -h))
    for pick in (lambda f: (f.q_rg, f.qd_rg), lambda f: rr.elasto_static_reference(f, p)):
        q_plus, q_minus, rate = pick(plus)[0], pick(minus)[0], pick(ff)[1]
        np.testing.assert_allclose((np.array(q_plus) - q_minus) / (2 * h), rate, atol=1e-6)
    np.testing.assert_allclose((np.array(plus.tensions) - minus.tensions) / (2 * h),
                               ff.tension_rates, atol=1e-4)
    assert max(abs(v) for v in ff.tension_rates) > 1.0  # the tensions do change


def test_elasto_static_lengths_hold_the_platform_at_the_desired_pose_at_rest():
    rp = params()
    p = rp.robot
    for t in (0.0, PATH.helix.duration):
        ff = rr.feed_forward(t, rp)
        desired = rb.Pose(ff.pose.position, ff.pose.quaternion)
        start = rb.Pose(tuple(v + 0.01 for v in desired.position),
                        rotation.multiply(rotation.from_rotation_vector((0.01, -0.01, 0.01)),
                                          desired.quaternion))
        l_u = rr.elasto_static_lengths(ff, p)
        q_es = rr.elasto_static_reference(ff, p)[0]
        np.testing.assert_allclose(unstretched_length(q_es, p.cables), l_u, rtol=0, atol=1e-12)
        for lengths, expect_exact in ((l_u, True), (ff.lengths, False)):
            pose = rb.static_equilibrium(lengths, p, start)
            miss = np.linalg.norm(np.array(pose.position) - desired.position)
            turn = (scipy_rotation(pose.quaternion) * scipy_rotation(desired.quaternion).inv())
            if expect_exact:
                assert miss < 1e-9 and np.linalg.norm(turn.as_rotvec()) < 1e-9
            else:  # the rigid reference's lengths let the platform sag by the elongation
                assert miss > 1e-3


def test_state_length_rates_match_the_motion_of_the_platform():
    p = cogiro()
    pose = rb.Pose((0.1, -0.2, 2.3), rotation.from_rotation_vector((0.1, 0.2, -0.1)))
    y = rb.state_from_pose(pose,
                           [0.0] * p.n, p, velocity=(0.3, -0.2, 0.1), omega=(0.2, -0.3, 0.4))
    dy = rb.rigid_rhs(0.0, y, [0.0] * (p.n + 6), p)[0]
    h = 1e-6
    shifted = [rr.state_lengths([a + s * h * b for a, b in zip(y, dy)], p)[0] for s in (1, -1)]
    np.testing.assert_allclose((np.array(shifted[0]) - shifted[1]) / (2 * h),
                               rr.state_lengths(y, p)[1], atol=1e-8)


def test_predictor_starts_at_the_desired_pose_and_adds_no_correction_at_rest():
    rp = params("icf")
    p = rp.robot
    # Before t = 0 the path holds its start (at t = 0 its jerk, and so the tensions' rate,
    # jumps from zero).
    z = rr.predictor_initial_state(rp, t0=-1.0)
    assert len(z) == rr.predictor_size(p.n)
    ff = rr.feed_forward(-1.0, rp)
    q_ed, qd_ed, pose = rr.reference_outputs("elasto_dynamic", ff, z, p)
    q_es, qd_es = rr.elasto_static_reference(ff, p)
    np.testing.assert_allclose(pose.position, HOME, atol=1e-9)
    np.testing.assert_allclose(q_ed, q_es, atol=1e-7)
    np.testing.assert_allclose(qd_ed, 0.0, atol=1e-12)
    # While the path holds its start the predictor stays there.
    for k in range(20):
        z = rr.predictor_step(-1.0 + 0.01 * k, z, 0.01, rp)
    np.testing.assert_allclose(rb.pose_of_state(z, p).position, HOME, atol=1e-8)


def test_bad_input_names_the_thing_at_fault():
    (problem,) = params(method="nope").problems()
    assert problem.startswith("method = 'nope' is unknown: allowed ")
    assert all(name in problem for name in ("qp", "icf", "cf"))
    assert any("h_max = -1.0 s" in m for m in params(h_max=-1.0).problems())
    with pytest.raises(ParameterError, match="reference model = 'spring' is unknown"):
        rr.reference_outputs("spring", rr.feed_forward(0.0, params("icf")), [], cogiro())
    # 60 kN pulling down: beyond the cables' 5000 N upper bounds.
    with pytest.raises(ReferenceModelError, match=r"t = 0 s: no tensions within \[t_min, t_max\]"):
        rr.feed_forward(0.0, params(f_ext=(0.0, 0.0, -6e4)))


# --- closed loop on CoGiRo -----------------------------------------------------------------
def closed_loop(model: str, stop: float = 3.0, step: float = 2e-3) -> dict:
    """CoGiRo following PATH under the joint PID with the ``model`` reference, in process.

    The discretisation of the co-simulation: at each communication point the PID sees the
    reference and the plant, its torque (feed-forward r t plus feedback) is held over the step,
    the plant (the rigid platform, rigid_body.advance) is integrated by RK4. The plant starts
    at rest at the static equilibrium of the reference's winch angles at t = 0.
    Returns the RMS and largest position [m] and orientation [rad] errors of P.
    """
    rp = params("icf")
    p, gains = rp.robot, rp.gains
    layout = rb.state_layout(p.n)
    ff = rr.feed_forward(0.0, rp)
    z = rr.predictor_initial_state(rp) if model == "elasto_dynamic" else []
    q_ref = rr.reference_outputs(model, ff, z, p)[0]
    y = rb.rest_state(q_ref, p, rb.Pose(ff.pose.position, ff.pose.quaternion))
    integral = [0.0] * p.n
    position, angle = [], []
    steps = int(round(stop / step))
    for k in range(steps + 1):
        pose = rb.pose_of_state(y, p)
        position.append(np.linalg.norm(np.array(pose.position) - ff.pose.position))
        turn = scipy_rotation(pose.quaternion) * scipy_rotation(ff.pose.quaternion).inv()
        angle.append(np.linalg.norm(turn.as_rotvec()))
        if k == steps:
            break
        t = k * step
        q_ref, qd_ref, _ = rr.reference_outputs(model, ff, z, p)
        e = [q_ref[i] - y[layout.q][i] for i in range(p.n)]
        e_rate = [qd_ref[i] - y[layout.qd][i] for i in range(p.n)]
        zeta = pid_output(e, e_rate, integral, ff.zeta, gains)
        integral = pid_integrate(e, e_rate, integral, ff.zeta, gains, step)
        if model == "elasto_dynamic":
            z = rr.predictor_step(t, z, step, rp, ff)
        y = rb.advance(y, t, step, (*zeta, *rp.f_ext, *rp.m_ext), p, rp.h_max)
        ff = rr.feed_forward((k + 1) * step, rp)
    rms = lambda v: math.sqrt(sum(x * x for x in v) / len(v))  # noqa: E731
    return {"position_rms": rms(position), "angle_rms": rms(angle),
            "position_max": max(position), "angle_max": max(angle)}


def test_closed_loop_on_cogiro_elasto_static_beats_rigid_and_predictor_beats_both():
    results = {m: closed_loop(m) for m in rr.RIGID_REFERENCE_MODELS}
    for model, r in results.items():
        print(f"{model}: position RMS {r['position_rms'] * 1e3:.4g} mm (max "
              f"{r['position_max'] * 1e3:.4g}), orientation RMS {r['angle_rms'] * 1e3:.4g} mrad "
              f"(max {r['angle_max'] * 1e3:.4g})")
    rigid, static, dynamic = (results[m] for m in rr.RIGID_REFERENCE_MODELS)
    assert rigid["position_rms"] > 1e-3  # the sag the rigid reference leaves
    for key in ("position_rms", "angle_rms"):
        assert static[key] < 0.1 * rigid[key]
        assert dynamic[key] < static[key]
