"""The cable-mass plant (components/physics/cable_plant.py, CdprCablePlant.fmu) against
independent results: the elastic catenary, the taut string, energy conservation, and
CdprPlant in the massless limit (co-simulated through the orchestrator)."""
from __future__ import annotations

import dataclasses
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import fsolve

from components.cdpr_cable_plant import linear_density
from components.physics import cable_plant as cp_
from components.physics.params import RobotParams
from orchestrator.cdpr.runner import run_in_memory
from orchestrator.cdpr.schema import ScenarioError, load_scenario, parse_scenario

REPO = Path(__file__).resolve().parents[1]
STEEL = 7850.0  # kg/m3
EE_HELD = (0.5, -0.5, 0.5)  # m


def _robot_around(ee, factor, **kw) -> RobotParams:
    """Robot whose unstretched cable lengths are ``factor`` times the chords to ``ee``."""
    b = np.array(RobotParams().b)
    chords = np.linalg.norm(b - np.array(ee), axis=1)
    return RobotParams(l0=tuple(factor * chords), **kw)


def elastic_catenary(span, l0, ea, w):
    """Elastic catenary (Irvine, Cable Structures, 1981, ch. 2) from the lower end, s the
    unstretched arc length, with the paper's law T = EA (1 - 1/lambda) for the stretch lambda
    (Irvine's Hooke law has lambda = 1 + T/EA): x' = lambda H / T, z' = lambda V / T with
    V = V0 + w s. Shooting on (H, V0) so that the end is at ``span`` = (horizontal, rise);
    returns s -> (x(s), z(s))."""
    lx, lz = span

    def shape(s, h, v0):
        def stretch(sig, comp):
            t = math.hypot(h, v0 + w * sig)
            return comp(sig) / (t * (1.0 - t / ea))
        x = quad(lambda g: stretch(g, lambda _g: h), 0.0, s, epsabs=1e-14, epsrel=1e-13)[0]
        z = quad(lambda g: stretch(g, lambda g_: v0 + w * g_), 0.0, s, epsabs=1e-14,
                 epsrel=1e-13)[0]
        return x, z

    def ends(unknowns):
        x, z = shape(l0, *unknowns)
        return [x - lx, z - lz]

    chord = math.hypot(lx, lz)
    t_guess = ea * (1.0 - l0 / chord)
    h, v0 = fsolve(ends, [t_guess * lx / chord, t_guess * lz / chord - w * l0 / 2], xtol=1e-13)
    return lambda s: shape(s, h, v0)


def test_static_sag_matches_elastic_catenary():
    """A taut steel 1 mm cable (0.1 % shorter than its chord), EE held: the sag below the chord
    at every node against the elastic catenary, within 0.5 % of the largest sag (N = 20)."""
    n, mu = 20, linear_density(STEEL, 1e-3)
    robot = _robot_around(EE_HELD, 0.999)
    params = cp_.CableParams(robot, mu, n)
    state = cp_.rest_state((0.0, 0.0, 0.0), params, ee=EE_HELD)
    b, ee = np.array(robot.b[0]), np.array(EE_HELD)
    horizontal = np.hypot(*(b - ee)[:2])
    profile = elastic_catenary((horizontal, (b - ee)[2]), robot.l0[0], robot.es,
                               mu * robot.gravity)
    seg = robot.l0[0] / (n + 1)
    chain_sag, cat_sag = [], []
    for j, p in enumerate(np.array(state.nodes[0])):  # from the exit point down
        along = np.hypot(*(p - ee)[:2]) / horizontal
        chain_sag.append(ee[2] + along * (b - ee)[2] - p[2])
        x, z = profile((n - j) * seg)  # unstretched length from the EE up to node j
        cat_sag.append(x / horizontal * (b - ee)[2] - z)
    chain_sag, cat_sag = np.array(chain_sag), np.array(cat_sag)
    assert cat_sag.max() > 1e-4  # a sag (m) well above rounding
    assert np.max(np.abs(chain_sag - cat_sag)) < 0.005 * cat_sag.max()


def _zero_crossings(t, y):
    k = np.nonzero(np.sign(y[:-1]) != np.sign(y[1:]))[0]
    return t[k] - y[k] * (t[k + 1] - t[k]) / (y[k + 1] - y[k])


def test_lowest_transverse_frequency_matches_taut_string():
    """Cable 1 taut (0.1 % strain) between exit point and a held EE, gravity ~0, plucked in its
    first mode shape: f = (1 / 2L) sqrt(T / mu) within 2 % (N = 20)."""
    n, mu = 20, linear_density(STEEL, 1e-3)
    robot = _robot_around(EE_HELD, 0.999, gravity=1e-9)
    params = cp_.CableParams(robot, mu, n)
    state = cp_.rest_state((0.0, 0.0, 0.0), params, ee=EE_HELD)
    b, ee = np.array(robot.b[0]), np.array(EE_HELD)
    axis = (b - ee) / np.linalg.norm(b - ee)
    normal = np.cross(axis, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    pluck = [tuple(np.array(p) + 1e-3 * math.sin(math.pi * (j + 1) / (n + 1)) * normal)
             for j, p in enumerate(state.nodes[0])]
    state = cp_.CableState(state.y, [pluck, *state.nodes[1:]], state.node_v)
    length = float(np.linalg.norm(b - ee))
    tension = cp_.tensions(state, params)[0][n // 2]
    mu_stretched = mu * robot.l0[0] / length
    expected = math.sqrt(tension / mu_stretched) / (2.0 * length)
    locks, h = cp_.Locks(ee=True, winches=True), 2e-4
    t, y = [], []
    for k in range(int(0.4 / h)):
        state = cp_.step(state, h, (0.0,) * 6, params, locks)
        t.append((k + 1) * h)
        y.append(float(np.dot(np.array(state.nodes[0][n // 2]) - ee, normal)))
    crossings = _zero_crossings(np.array(t), np.array(y))
    measured = (len(crossings) - 1) / (2.0 * (crossings[-1] - crossings[0]))
    assert len(crossings) >= 8
    assert measured == pytest.approx(expected, rel=0.02)


def _energy_drift(h, duration=0.5):
    """Largest |E(t) - E(0)| over ``duration`` [J] of the free EE on three steel 1 mm cables
    (N = 4, winches braked, no damping), launched at 0.05 m/s, and the kinetic energy given."""
    params = cp_.CableParams(_robot_around((0.5, -1.0, 0.25), 1.0), linear_density(STEEL, 1e-3), 4)
    state = cp_.rest_state((0.0, 0.0, 0.0), params)
    kick = (0.05, 0.0, 0.0)
    b = params.robot.b
    node_v = [[tuple(kick[k] * (j + 1) / 5 for k in range(3)) for j in range(4)] for _ in b]
    y = list(state.y)
    y[3:6] = kick
    state = cp_.CableState(y, state.nodes, node_v)
    e0 = cp_.mechanical_energy(state, params)
    kinetic = cp_.mechanical_energy(state, params) - cp_.mechanical_energy(
        cp_.CableState(state.y[:3] + [0.0] * 3 + state.y[6:], state.nodes,
                       [[(0.0,) * 3] * 4] * 3), params)
    locks, worst = cp_.Locks(winches=True), 0.0
    for _ in range(int(duration / h)):
        state = cp_.step(state, h, (0.0,) * 6, params, locks)
        worst = max(worst, abs(cp_.mechanical_energy(state, params) - e0))
    return worst, kinetic


def test_energy_is_conserved_without_damping():
    """Kinetic + gravity + strain energy is constant up to SDIRK2's dissipation: a small fraction
    of the energy given, and shrinking with the step at least as h^2."""
    coarse, kinetic = _energy_drift(4e-4)
    fine, _ = _energy_drift(2e-4)
    assert fine < 1e-6 * kinetic
    assert fine < coarse / 3.0


def test_massless_limit_follows_cdpr_plant(fmu_dir, tmp_path):
    """Density 1e-6 of steel's (N = 2): the co-simulated EE path of the paper's elasto-static
    scenario within 1e-5 m of CdprPlant's over the 15 s."""
    source = REPO / "scenarios" / "paper" / "elasto_static.toml"
    base = load_scenario(source)
    runs = {}
    for name, extra in (("rigid_cables", {}),
                        ("light_cables", {"plant": {"fmu": "CdprCablePlant"},
                                          "parameters": {"plant": {"rho_cable": STEEL * 1e-6,
                                                                   "n_nodes": 2}}})):
        data = {"controller": {"reference_model": base.controller.reference_model},
                "simulation": {"stop_time": 15.0, "step_size": 1e-3}, **extra}
        run = run_in_memory(parse_scenario(data, source=name), fmu_dir)
        assert run.outcome.as_dict()["status"] == "completed"
        runs[name] = np.array([run.series[f"plant.x[{k}]"] for k in (1, 2, 3)])
    assert runs["light_cables"].shape == runs["rigid_cables"].shape
    assert np.max(np.linalg.norm(runs["light_cables"] - runs["rigid_cables"], axis=0)) < 1e-5


def test_plant_switch_names_our_fmus(tmp_path):
    """[plant] fmu takes only our plant FMUs' names, and not together with [fmus] plant."""
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"plant": {"fmu": "CdprRope"}, "fmus": {"pid": "x.fmu"}}, source="s.toml")
    assert "[plant] fmu: 'CdprRope' is not allowed; allowed values: CdprPlant, CdprCablePlant" \
        in str(err.value)
    with pytest.raises(ScenarioError) as err:
        parse_scenario({"plant": {"fmu": "CdprCablePlant"}, "fmus": {"plant": "p.fmu"}},
                       source="s.toml")
    assert "both choose the plant FMU" in str(err.value)
    assert parse_scenario({"plant": {"fmu": "CdprCablePlant"}}).plant_fmu == "CdprCablePlant"


# --- the switch carries to the export and to the other masters --------------------------------
OTHER_STOP, OTHER_H, OTHER_TOL = 0.5, 1e-3, 1e-9  # s, s, m


def _on_cable_plant(stop, **settings):
    from other_tools import jacobi_variant
    base = jacobi_variant(REPO / "scenarios" / "paper" / "elasto_static.toml", stop, **settings)
    return dataclasses.replace(base, plant_fmu="CdprCablePlant")


def _ours(tmp_path, fmu_dir, tag, **settings):
    from orchestrator.cdpr.results import Results
    from orchestrator.cdpr.runner import run_scenario
    summary = run_scenario(_on_cable_plant(OTHER_STOP, **settings), tmp_path / tag, fmu_dir,
                           progress=False)
    assert summary["status"] == "completed", summary["error"]
    return Results.from_csv(summary["results_csv"]).vector("plant", "x")


@pytest.fixture(scope="module")
def exported_cable(tmp_path_factory, fmu_dir):
    from orchestrator.cdpr.export import export
    return export(_on_cable_plant(OTHER_STOP), tmp_path_factory.mktemp("export_cable"), fmu_dir)


def test_export_carries_the_cable_plant(exported_cable):
    with zipfile.ZipFile(exported_cable["ssp"]) as z:
        names = set(z.namelist())
        ssd = z.read("SystemStructure.ssd").decode()
    assert "resources/CdprCablePlant.fmu" in names and "resources/CdprPlant.fmu" not in names
    assert 'source="resources/CdprCablePlant.fmu"' in ssd
    osp = Path(exported_cable["osp"])
    assert (osp.parent / "CdprCablePlant.fmu").is_file()
    assert "CdprCablePlant.fmu" in osp.read_text()


def test_fmpy_ssp_runs_the_exported_cable_plant_as_we_do(exported_cable, tmp_path, fmu_dir):
    from other_tools import run_fmpy_ssp
    theirs = run_fmpy_ssp(exported_cable["ssp"], OTHER_STOP, OTHER_H)
    mine = _ours(tmp_path, fmu_dir, "zero", initial_inputs="zero")
    assert len(theirs) == len(mine) - 1
    assert np.max(np.abs(theirs - mine[1:])) < OTHER_TOL


def test_libcosim_runs_the_exported_cable_plant_as_we_do(exported_cable, tmp_path, fmu_dir):
    from other_tools import run_libcosim
    ok, theirs = run_libcosim(Path(exported_cable["osp"]).parent, int(round(OTHER_STOP / OTHER_H)))
    assert ok
    mine = _ours(tmp_path, fmu_dir, "ns", time_grid="nanoseconds")
    assert np.max(np.abs(theirs - mine)) < OTHER_TOL


def test_c_master_under_env_i_runs_the_cable_plant(c_master, tmp_path, fmu_dir):
    """tests/c_host/master.c with nothing but PATH in its environment (env -i)."""
    from c_hosts import BARE_ENV, c_master_system, run_hidden
    from orchestrator.cdpr.export import resolve
    workdir = tmp_path / "host"
    workdir.mkdir()
    system = c_master_system(resolve(_on_cable_plant(OTHER_STOP), fmu_dir), workdir, OTHER_STOP,
                             OTHER_H)
    csv = workdir / "x.csv"
    proc = run_hidden([], [str(c_master), str(system), str(csv)], BARE_ENV, workdir)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    theirs = np.loadtxt(csv, delimiter=",", skiprows=1)
    mine = _ours(tmp_path, fmu_dir, "jacobi")
    assert theirs.shape == (len(mine) - 1, 4)
    assert np.max(np.abs(theirs[:, 1:] - mine[1:])) < OTHER_TOL


def test_study_overrides_the_plant_and_the_robot_of_every_scenario():
    from orchestrator.cdpr.schema import StudyError, parse_study
    scenario = str(REPO / "scenarios" / "paper" / "rigid.toml")
    study = parse_study({"study": {"scenarios": [scenario]}, "plant": {"fmu": "CdprCablePlant"},
                         "robot": {"rho_cable": 7850.0}})
    assert study.plant == {"fmu": "CdprCablePlant"} and study.robot == {"rho_cable": 7850.0}
    with pytest.raises(StudyError) as err:
        parse_study({"study": {"scenarios": [scenario]}, "plant": {"fmu": "Rope", "n": 1}},
                    source="s.toml")
    lines = err.value.problems
    assert "s.toml: [plant] fmu: 'Rope' is not allowed; allowed values: CdprPlant, CdprCablePlant" \
        in lines
    assert "s.toml: [plant]: unknown key 'n'; allowed keys: fmu" in lines


def test_cable_plant_has_every_variable_of_cdpr_plant(fmu_dir):
    """Exactly CdprPlant's interface plus its own: every variable of CdprPlant.fmu, with the same
    causality, variability and unit, is in CdprCablePlant.fmu."""
    from fmpy import read_model_description

    def variables(name):
        md = read_model_description(str(fmu_dir / f"{name}.fmu"))
        return {v.name: (v.causality, v.variability, v.unit or (v.declaredType.unit if
                                                                v.declaredType else None))
                for v in md.modelVariables}

    plant, cable = variables("CdprPlant"), variables("CdprCablePlant")
    assert {n: cable.get(n) for n in plant} == plant
    assert set(cable) - set(plant) == {"rho_cable", "mu_cable", "n_nodes"}


def test_cable_plant_measures_its_winches_as_cdpr_plant_does(fmu_dir):
    """The same sensing: with a 2^18 counts/rev encoder the measured angle is a whole number of
    counts; without noise settings both plants give q = q_init at t = 0."""
    counts = 2 ** 18
    data = {"plant": {"fmu": "CdprCablePlant"},
            "sensing": {"encoder_counts": counts},
            "simulation": {"stop_time": 0.02, "step_size": 1e-3}}
    run = run_in_memory(parse_scenario(data, source="cable_sensing"), fmu_dir)
    assert run.outcome.as_dict()["status"] == "completed"
    for k in (1, 2, 3):
        q = np.asarray(run.series[f"plant.q[{k}]"]) * counts / (2.0 * math.pi)
        assert np.max(np.abs(q - np.round(q))) < 1e-6
        assert len(set(np.round(q))) > 1  # the winches move: it is not one constant reading
