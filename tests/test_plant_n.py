"""The plants for N cables (issue 28): the massless plant's and the cable plant's models
(components/physics/plant.PlantModel, cable_plant.CablePlantModel) and slaves (CdprPlant,
CdprCablePlant) for the paper robot against the code before N cables (bit for bit), and for
the paper robot with a fourth cable (robots/paper4.toml) against physics: energy, rest,
the massless limit, and the cables' order."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from components import cdpr_plant, cdpr_variables
from components.physics import cable_plant, plant
from components.physics.params import HelixParams, RobotParams
from components.physics.geometry import cable_vectors
from components.physics.trajectory import start_point

REPO = Path(__file__).resolve().parents[1]
from base_tree import WHY_NOT, base_tree

#: robots/paper4.toml: the paper's robot with a fourth exit point, tensions in [5, 500] N.
PAPER4_EXIT_POINTS = ((2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5), (2.0, 2.0, 3.5))


def paper4(**kw) -> RobotParams:
    """The paper4 robot homed at the default trajectory start (q = 0 there)."""
    l0 = cable_vectors(start_point(HelixParams()), PAPER4_EXIT_POINTS)[0]
    data = {"r": 0.05, "inertia": 1e-3, "friction": 1e-3, **kw}
    return RobotParams(b=PAPER4_EXIT_POINTS, t_min=5.0, t_max=500.0, l0=l0, **data)


# --- bit for bit against the code before N cables (N = 3) -------------------------------------
#: Run in a fresh interpreter with a source tree first on sys.path; prints the results as JSON
#: (floats round-trip exactly through json's repr).
_SCRIPT = r'''
import json, random, sys
sys.path.insert(0, sys.argv[1])
from components.physics import cable_plant as cp, plant
from components.physics.params import RobotParams
from components.cdpr_plant import CdprPlant
from components.cdpr_cable_plant import CdprCablePlant

rng = random.Random(28)
out = {"physics": [], "slaves": {}}
robot = RobotParams(l0=(2.9, 3.1, 2.6))
for k in range(6):
    damping = rng.choice([0.0, 3.0])
    p = RobotParams(l0=(2.9, 3.1, 2.6), damping=damping, r=[rng.uniform(0.04, 0.06) for _ in range(3)])
    params = cp.CableParams(p, rng.uniform(1e-4, 1e-2), rng.choice([1, 2, 5]))
    q = [rng.uniform(-0.5, 0.5) for _ in range(3)]
    f_ext = [rng.uniform(-5, 5) for _ in range(3)]
    state = cp.rest_state(q, params, f_ext)
    kick = lambda v, a: tuple(c + rng.uniform(-a, a) for c in v)
    state = cp.CableState(list(kick(state.y[:3], 1e-6) + kick(state.y[3:], 1e-2)),
                          [[kick(pt, 1e-6) for pt in c] for c in state.nodes],
                          [[kick(w, 1e-2) for w in c] for c in state.node_v])
    u = [rng.uniform(0.0, 8.0) for _ in range(3)] + f_ext
    locks = cp.Locks(ee=k == 4, winches=k == 5)
    rec = {"rest": cp.flatten(state), "tensions": cp.tensions(state, params),
           "energy": cp.mechanical_energy(state, params), "masses": cp.masses(q, params)}
    for _ in range(3):
        state = cp.step(state, rng.uniform(2e-4, 2e-3), u, params, locks)
    rec["stepped"] = cp.flatten(state)
    rec["unflatten"] = cp.flatten(cp.unflatten(cp.flatten(state), params.nodes))
    y = plant.rest_state(q, p, f_ext)
    y = [c + rng.uniform(-1e-3, 1e-3) for c in y]
    rec["plant"] = plant.integrate(plant.plant_rhs, 0.0, y, 3e-3, u, p, 1e-3)
    out["physics"].append(rec)


def run(cls, values, steps=500):
    slave = cls(instance_name="bits")
    slave.setup_experiment(0.0)
    vr = {v.name: v.value_reference for v in slave.vars.values()}
    def setn(mapping):
        for name, value in mapping.items():
            var = slave.vars[vr[name]]
            setter = {"Real": slave.set_real, "Integer": slave.set_integer}[type(var).__name__]
            setter([vr[name]], [value])
    setn(values)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    names = [n for n in vr if n.split("[")[0] in ("x", "v", "q", "qd", "tau")]
    hold = [slave.get_real([vr[f"zeta[{i}]"]])[0] for i in (1, 2, 3)]
    rows = [slave.get_real([vr[n] for n in names])]
    for k in range(steps):
        t = k * 1e-3
        setn({f"zeta[{i}]": hold[i - 1] * (1.0 + 0.05 * ((k // 50 + i) % 3 - 1)) for i in (1, 2, 3)})
        setn({"f_ext[1]": 2.0 * (k % 7 - 3)})
        rows.append([slave.do_step(t, 1e-3), *slave.get_real([vr[n] for n in names])])
    return {"names": names, "rows": rows, "log": [m.msg for m in slave.log_queue]}


out["slaves"]["plant"] = run(CdprPlant, {})
out["slaves"]["plant_noisy"] = run(CdprPlant, {"encoder_counts": 4096, "q_noise": 1e-4,
                                               "qd_noise": 1e-3, "noise_seed": 7, "c_damp": 20.0,
                                               "q_init[2]": 0.1})
out["slaves"]["cable_plant"] = run(CdprCablePlant, {"rho_cable": 7850.0})
out["slaves"]["cable_plant_n3"] = run(CdprCablePlant, {"n_nodes": 3, "c_damp": 20.0,
                                                       "q_init[1]": -0.1, "h_max": 4e-4}, 200)
print(json.dumps(out))
'''


def _results_of(tree: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", _SCRIPT, str(tree)], capture_output=True,
                          text=True, env=env, cwd=tree, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def both_trees():
    before = base_tree()
    if before is None:
        pytest.skip(WHY_NOT)
    return _results_of(before), _results_of(REPO)


def test_cable_plant_physics_is_bit_identical_to_before_for_three_cables(both_trees):
    before, now = both_trees
    assert len(now["physics"]) == 6
    assert now["physics"] == before["physics"]


@pytest.mark.parametrize("run", ["plant", "plant_noisy", "cable_plant", "cable_plant_n3"])
def test_plant_slaves_are_bit_identical_to_before_for_three_cables(both_trees, run):
    """Every output at every communication point over 0.5 s (0.2 s for the last), and the log."""
    before, now = both_trees
    assert len(now["slaves"][run]["rows"]) > 200
    assert all(row[0] is True for row in now["slaves"][run]["rows"][1:])  # every step taken
    assert now["slaves"][run] == before["slaves"][run]


# --- four cables (paper4) ---------------------------------------------------------------------
def _holding_rest(robot):
    y = plant.rest_state((0.0,) * robot.n, robot)
    return y, plant.holding_torques(y, robot)


def test_plant_conserves_energy_for_four_cables_without_damping():
    """Winches held (the paper's law is a potential at fixed l_u), fixed torques and force, no
    damping, the EE launched: kinetic + gravity + strain - work is constant over 1 s up to
    RK4's error (1e-7 of the kinetic energy given), and that error shrinks steeply with h."""
    robot = paper4(inertia=1e12, friction=0.0)
    zeta, f_ext = (0.5, 0.2, 0.1, 0.3), (1.0, -2.0, 0.5)

    def drift(h):
        y, _ = _holding_rest(robot)
        y[3:6] = (0.03, -0.02, 0.04)
        model = plant.PlantModel(plant.PlantParams(robot, (0.0,) * 4, h))
        inputs = plant.PlantInputs(zeta, f_ext)
        e0 = plant.mechanical_energy(y, zeta, f_ext, robot)
        worst = 0.0
        for k in range(100):
            y = model.advance(y, k * 1e-2, 1e-2, inputs)
            worst = max(worst, abs(plant.mechanical_energy(y, zeta, f_ext, robot) - e0))
        return worst

    kinetic = 0.5 * robot.mass * (0.03 ** 2 + 0.02 ** 2 + 0.04 ** 2)
    coarse, fine = drift(2e-3), drift(1e-3)
    assert fine < 1e-7 * kinetic
    assert coarse / fine > 10.0


def test_rest_state_is_an_equilibrium_for_four_cables():
    """The holding torques keep the rest state still: the EE and all four winches."""
    robot = paper4()
    y0, hold = _holding_rest(robot)
    assert len(y0) == 14 and all(t > 0.0 for t in plant.plant_rhs(0.0, y0, (*hold, 0, 0, 0), robot)[1])
    model = plant.PlantModel(plant.PlantParams(robot, (0.0,) * 4, 1e-3))
    y = y0
    for k in range(200):
        y = model.advance(y, k * 1e-3, 1e-3, plant.PlantInputs(hold, (0.0, 0.0, 0.0)))
    assert max(map(abs, np.subtract(y, y0))) < 1e-9


def _light_cable_model(robot, nodes=2):
    cables = cable_plant.CableParams(robot, 1e-9, nodes)
    return cable_plant.CablePlantModel(cable_plant.CablePlantParams(cables, (0.0,) * robot.n,
                                                                    2e-4))


def test_cable_plant_with_very_light_cables_follows_the_massless_plant_for_four_cables():
    """Cables of 1e-9 kg/m: the EE and winch angles of CdprPlant's model within 1e-6 (m, rad),
    the winch speeds within 1e-3 rad/s, the tensions within 1e-4 of themselves."""
    robot = paper4(damping=5.0)
    heavy = plant.PlantModel(plant.PlantParams(robot, (0.0,) * 4, 1e-4))
    light = _light_cable_model(robot)
    _, hold = _holding_rest(robot)
    y, z = None, None
    for k in range(300):
        zeta = tuple(h * (1.0 + 0.05 * math.sin(20.0 * k * 1e-3 + i)) for i, h in enumerate(hold))
        inputs = plant.PlantInputs(zeta, (0.0, 3.0, 0.0))
        if y is None:
            y, z = heavy.initial_state(inputs), light.initial_state(inputs)
        y = heavy.advance(y, k * 1e-3, 1e-3, inputs)
        z = light.advance(z, k * 1e-3, 1e-3, inputs)
    a, b = heavy.outputs(y, inputs), light.outputs(z, inputs)
    assert set(a) == set(b) == {"x", "v", "q", "qd", "tau"}
    assert len(b["q"]) == len(b["qd"]) == len(b["tau"]) == 4
    assert abs(a["x"][1] - plant.rest_state((0.0,) * 4, robot)[1]) > 1e-4  # it moved
    np.testing.assert_allclose(b["x"], a["x"], atol=1e-6)
    np.testing.assert_allclose(b["q"], a["q"], atol=1e-6)
    # qd carries the winches' fast mode (~200 rad/s), where SDIRK2's phase error shows
    np.testing.assert_allclose(b["qd"], a["qd"], atol=1e-3)
    np.testing.assert_allclose(b["tau"], a["tau"], rtol=1e-4)


@pytest.mark.parametrize("which", ["plant", "cable_plant"])
def test_permuting_the_cables_permutes_q_qd_tau(which):
    """The robot with its cables in another order gives the same motion and the per-cable
    results (q, qd, tau, and the cable plant's node chains) in that order."""
    perm = (2, 0, 3, 1)
    robot = paper4(damping=5.0, r=(0.05, 0.045, 0.055, 0.05))
    permuted = RobotParams(b=[robot.b[i] for i in perm], t_min=5.0, t_max=500.0,
                           l0=[robot.l0[i] for i in perm], damping=5.0,
                           r=[robot.r[i] for i in perm], inertia=1e-3, friction=1e-3)
    q_init = (0.0, 1e-4, 0.0, -1e-4)

    def model(rb, q):
        if which == "plant":
            return plant.PlantModel(plant.PlantParams(rb, q, 5e-4))
        cables = cable_plant.CableParams(rb, 2e-3, 2)
        return cable_plant.CablePlantModel(cable_plant.CablePlantParams(cables, q, 1e-3))

    _, hold = _holding_rest(robot)
    zeta = tuple(h * s for h, s in zip(hold, (1.01, 0.98, 1.0, 1.03)))
    runs = []
    for rb, order in ((robot, range(4)), (permuted, perm)):
        m = model(rb, tuple(q_init[i] for i in order))
        inputs = plant.PlantInputs(tuple(zeta[i] for i in order), (0.5, 0.0, -1.0))
        s = m.initial_state(inputs)
        for k in range(50):
            s = m.advance(s, k * 1e-3, 1e-3, inputs)
        runs.append(m.outputs(s, inputs))
    a, b = runs
    np.testing.assert_allclose(b["x"], a["x"], rtol=0, atol=1e-12)
    for name in ("q", "qd", "tau"):
        np.testing.assert_allclose(b[name], [a[name][i] for i in perm], rtol=1e-9, atol=1e-9)
    assert max(abs(v) for v in a["qd"]) > 1e-4  # the winches moved


# --- the slaves built for four cables -----------------------------------------------------------
PAPER4_ROBOT = {**cdpr_variables.ROBOT, "name": "paper4", "exit_points": PAPER4_EXIT_POINTS,
                **{k: (cdpr_variables.ROBOT[k][0],) * 4 for k in
                   ("drum_radius", "winch_inertia", "viscous_friction", "torque_limit")},
                "t_min": (5.0,) * 4, "t_max": (500.0,) * 4}


@pytest.fixture
def four_cables(monkeypatch):
    """The slaves as a build for paper4 makes them (robot_data with four cables)."""
    for module in (cdpr_variables, cdpr_plant):
        monkeypatch.setattr(module, "ROBOT", PAPER4_ROBOT)
    monkeypatch.setattr(cdpr_variables, "N_CABLES", 4)
    monkeypatch.setattr(cdpr_variables.CdprSlave, "n_cables", 4)
    from components import cdpr_cable_plant
    monkeypatch.setattr(cdpr_cable_plant, "ROBOT", PAPER4_ROBOT)
    return cdpr_plant.CdprPlant, cdpr_cable_plant.CdprCablePlant


def _slave(cls, **values):
    slave = cls(instance_name="four")
    slave.setup_experiment(0.0)
    vr = {v.name: v.value_reference for v in slave.vars.values()}
    for name, value in values.items():
        setter = slave.set_integer if isinstance(value, int) else slave.set_real
        setter([vr[name]], [value])
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave, vr


@pytest.mark.parametrize("which", [0, 1])
def test_slave_for_four_cables_starts_still_with_its_default_torques(four_cables, which):
    """Every per-cable variable has four elements; the default l0 and holding torques are those
    of paper4 at the trajectory start, and hold the plant still."""
    cls = four_cables[which]
    slave, vr = _slave(cls)
    for name in ("zeta", "q", "qd", "tau", "l0", "q_init", "r", "J", "f_v", "q0"):
        assert f"{name}[4]" in vr and f"{name}[5]" not in vr, name
    l0 = [slave.get_real([vr[f"l0[{i}]"]])[0] for i in (1, 2, 3, 4)]
    assert l0 == list(paper4().l0)
    x0 = [slave.get_real([vr[f"x[{k}]"]])[0] for k in (1, 2, 3)]
    for k in range(100):
        assert slave.do_step(k * 1e-3, 1e-3)
    x = [slave.get_real([vr[f"x[{k}]"]])[0] for k in (1, 2, 3)]
    assert max(map(abs, np.subtract(x, x0))) < 1e-8
    assert all(slave.get_real([vr[f"tau[{i}]"]])[0] > 0.0 for i in (1, 2, 3, 4))


def test_slave_warns_when_the_fourth_cable_goes_slack(four_cables):
    """Paying out cable 4 (q_init) lets it go slack: the warning names cable 4."""
    slave, vr = _slave(four_cables[0], **{"q_init[4]": -2.0})
    assert slave.get_real([vr["tau[4]"]])[0] == 0.0
    assert slave.do_step(0.0, 1e-3)
    warnings = [m.msg for m in slave.log_queue if "slack" in m.msg]
    assert any("cable 4 is slack" in w for w in warnings), warnings
    assert not any("cable 1 is slack" in w for w in warnings)


def test_slave_for_four_cables_declares_initial_dependencies_per_cable(four_cables):
    """q[4] depends initially on q_init[4] alone of the q_init; x and tau on all of b and l0."""
    slave = four_cables[0](instance_name="deps")
    deps = slave.table.initial_dependencies
    q4 = deps("q[4]")
    assert "q_init[4]" in q4 and "q_init[1]" not in q4
    assert {"l0[4]", "b[4,3]", "q_init[4]", "r[4]"} <= set(deps("tau[4]"))
    assert {"l0[4]", "q_init[4]"} <= set(deps("x[1]"))
