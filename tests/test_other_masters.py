"""The same system run by independent masters: libcosim, fmpy's SSP runner, an FMU container,
a C master and OMSimulator.

All but OMSimulator use Jacobi coupling; our orchestrator in Jacobi mode, with the setting that
matches how each tool initializes and counts time, must reproduce its EE trajectory to 1e-9 m:

- libcosim counts time in integer nanoseconds, so its step sizes differ from 1 ms in the last
  bits: ours runs with ``time_grid = "nanoseconds"``. It propagates outputs to inputs during
  and after initialization, as our default ``initial_inputs = "resolved"`` does (our FMUs
  compute their outputs in initialization mode).
- fmpy's SSP runner (0.3.32) starts every connected input at 0.0 and never reads outputs after
  initialization: ours runs with ``initial_inputs = "zero"``. Its time is a running sum of
  floats and its loop runs while t < stop, so it is given stop - h/2 to make exactly N steps.
- fmu-manipulation-toolbox's container in its default (parallel) mode is Jacobi with
  consistent initial values and t = t0 + n h: our default Jacobi settings.

The rigid scenario is not covered there: with the rigid gains the one-step Jacobi delay makes
the winch loop unstable at 1 ms in every one of these tools, ours included (see the last tests).

OMSimulator's fixed-step master reads the FMUs' ModelStructure and updates the inputs in
dependency order at each communication point, so the PID's torque uses the plant's outputs of
the same point, as our Gauss-Seidel master does: it runs the exported paper scenarios, all
four, and must reproduce our Gauss-Seidel run to 1e-9 m.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from orchestrator.cdpr.export import export, resolve
from orchestrator.cdpr.reproduce import paper_scenario_dir
from orchestrator.cdpr.results import Results
from orchestrator.cdpr.runner import run_scenario
from orchestrator.cdpr.schema import load_scenario

from c_hosts import BARE_ENV, c_master_system
from other_tools import (OMSIMULATOR, build_container, fmpy_ssp_parameter_set, jacobi_variant,
                         run_container, run_fmpy_ssp, run_libcosim, run_omsimulator)

pytest.importorskip("libcosimpy")  # in the test extra on Python 3.11 to 3.14 (its wheels)

REPO = Path(__file__).resolve().parents[1]
#: The OSP system structure schema 0.1.1 as the Open Simulation Platform publishes it (MPL-2.0).
OSP_XSD = REPO / "tests" / "data" / "osp" / "OspSystemStructure.xsd"
STRATEGIES = ("elasto_static", "elasto_dynamic", "elasto_dynamic_open_loop")
H, STOP = 1e-3, 15.0
N = int(round(STOP / H))
TOL = 1e-9  # m


def jacobi_scenario(name, stop=STOP, **settings):
    """A paper scenario switched to Jacobi coupling with the given settings."""
    return jacobi_variant(paper_scenario_dir() / f"{name}.toml", stop, **settings)


def ours(tmp, fmu_dir, name, stop=STOP, **settings):
    summary = run_scenario(jacobi_scenario(name, stop, **settings), tmp / f"ours_{name}_{len(settings)}"
                           f"_{'_'.join(settings.values())}", fmu_dir, progress=False)
    assert summary["status"] == "completed", summary["error"]
    return Results.from_csv(summary["results_csv"]).vector("plant", "x")


@pytest.fixture(scope="module")
def exported(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("export")
    return {name: export(jacobi_scenario(name), out / name, fmu_dir) for name in STRATEGIES}


# --- the exported files ------------------------------------------------------------------------
def test_export_writes_a_valid_ssp(exported):
    """SSP 1.0, against the copy of the schema that ships with fmpy."""
    import fmpy
    ssd_schema = etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "ssp" / "schema" /
                                          "SystemStructureDescription.xsd"))
    for name, written in exported.items():
        with zipfile.ZipFile(written["ssp"]) as z:
            names = set(z.namelist())
            ssd = etree.fromstring(z.read("SystemStructure.ssd"))
        assert {"resources/CdprReference.fmu", "resources/CdprPid.fmu",
                "resources/CdprPlant.fmu"} <= names
        assert ssd_schema.validate(ssd), ssd_schema.error_log
        for fmu in ("CdprReference.fmu", "CdprPid.fmu", "CdprPlant.fmu"):
            assert (Path(written["osp"]).parent / fmu).is_file()


def test_export_writes_a_valid_osp_structure(exported):
    """Against the OSP schema 0.1.1 (tests/data/osp/); libcosim also validates the file against
    its embedded copy of the schema when the tests below load it."""
    osp_schema = etree.XMLSchema(file=str(OSP_XSD))
    for written in exported.values():
        assert osp_schema.validate(etree.parse(written["osp"])), osp_schema.error_log


def test_export_writes_resolved_values_as_plain_numbers(exported, fmu_dir):
    written = exported["elasto_dynamic"]
    params = written["parameters"]
    assert params["reference"]["model"] == 2
    # q_init = q_ref(0) of the reference, the elasto-static elongation wound in (> 0 rad)
    q_init = [params["plant"][f"q_init[{i}]"] for i in (1, 2, 3)]
    assert all(q > 0.0 for q in q_init)
    l0 = [params["plant"][f"l0[{i}]"] for i in (1, 2, 3)]
    np.testing.assert_allclose(l0, [3.5443617196894563, 4.534589286804263, 4.534589286804263],
                               rtol=1e-15)
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
    with zipfile.ZipFile(written["ssp"]) as z:
        ssd = etree.fromstring(z.read("SystemStructure.ssd"))
    plant = ssd.find(".//ssd:Component[@name='plant']", ns)
    value = plant.find(".//ssv:Parameter[@name='q_init[1]']/ssv:Real", ns).get("value")
    assert float(value) == q_init[0]
    ref = ssd.find(".//ssd:Component[@name='reference']", ns)
    assert ref.find(".//ssv:Parameter[@name='model']/ssv:Integer", ns).get("value") == "2"
    osp = etree.parse(written["osp"]).getroot()
    o = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    node = osp.find(".//o:Simulator[@name='plant']/o:InitialValues/o:InitialValue[@variable='l0[2]']/o:Real", o)
    assert float(node.get("value")) == l0[1]


def test_export_cli(tmp_path, fmu_dir):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cdpr.cli", "export",
                           str(paper_scenario_dir() / "elasto_static.toml"), "--out", str(tmp_path),
                           "--fmus", str(fmu_dir)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "elasto_static.ssp").is_file()
    assert (tmp_path / "osp" / "OspSystemStructure.xml").is_file()
    # a Gauss-Seidel scenario: the warning says which tool couples how
    assert "warning:" in proc.stderr and "gauss-seidel coupling" in proc.stderr
    assert "OMSimulator resolves the PID's feedthrough in dependency order" in proc.stderr
    assert "libcosim, fmpy's SSP runner and the FMU container run the exported system with " \
           "Jacobi" in proc.stderr


def test_export_carries_the_step_size_for_libcosim_and_for_omsimulator(exported):
    from orchestrator.cdpr.export import NS as ns
    with zipfile.ZipFile(exported["elasto_static"]["ssp"]) as z:
        ssd = etree.fromstring(z.read("SystemStructure.ssd"))
    osp = ssd.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation"
                   "[@type='com.opensimulationplatform']/osp:Algorithm/osp:FixedStepAlgorithm", ns)
    oms = ssd.find("ssd:System/ssd:Annotations/ssc:Annotation[@type='org.openmodelica']/"
                   "oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster", ns)
    assert float(osp.get("baseStepSize")) == H
    assert float(oms.get("stepSize")) == H and oms.get("description") == "oms-ma"


# --- libcosim ----------------------------------------------------------------------------------
@pytest.mark.parametrize("name", STRATEGIES)
def test_libcosim_osp_and_ssp_match_our_jacobi_master(exported, tmp_path, fmu_dir, name):
    written = exported[name]
    ok, from_osp = run_libcosim(Path(written["osp"]).parent, N)
    assert ok
    ok, from_ssp = run_libcosim(written["ssp"], N)
    assert ok
    mine = ours(tmp_path, fmu_dir, name, time_grid="nanoseconds")
    assert np.max(np.abs(from_osp - mine)) < TOL
    assert np.max(np.abs(from_ssp - mine)) < TOL
    exact_grid = ours(tmp_path, fmu_dir, name)
    # Documented, not hidden: with t0 + k h instead of libcosim's nanoseconds the two drift
    # apart by rounding in the step sizes, far below the physics but measurable.
    assert np.max(np.abs(exact_grid - mine)) > 0.0


def test_libcosim_ignores_enumerations_so_the_export_packs_integers(exported, tmp_path, fmu_dir):
    """libcosim ignores FMI 2.0 Enumeration variables: the OSP structure with the FMUs as built
    (reference.model an Enumeration) is refused, which is why the export packs them with the
    Enumeration declared as the Integer it is set with; the packed FMU differs in nothing else.
    When libcosim reads Enumerations, this test fails and the Integer declaration can go."""
    import zipfile as zf
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel.ERROR)
    osp = Path(exported["elasto_static"]["osp"]).parent
    as_built = tmp_path / "as_built"
    shutil.copytree(osp, as_built)
    shutil.copy2(fmu_dir / "CdprReference.fmu", as_built / "CdprReference.fmu")
    with pytest.raises(AssertionError, match="No such variable: reference:model"):
        CosimExecution.from_osp_config_file(osp_path=str(as_built))
    with zf.ZipFile(fmu_dir / "CdprReference.fmu") as built, \
            zf.ZipFile(osp / "CdprReference.fmu") as packed:
        assert built.namelist() == packed.namelist()
        differ = [n for n in built.namelist() if built.read(n) != packed.read(n)]
        assert differ == ["modelDescription.xml"]
        assert b"<Enumeration" in built.read("modelDescription.xml")
        assert b"<Enumeration" not in packed.read("modelDescription.xml")


def test_nanosecond_time_grid_is_libcosims():
    """libcosim keeps integer ns and converts each time point as ns / 1e9 (to_double_time_point);
    the step it passes is the difference of two converted points (to_double_duration)."""
    from orchestrator.core.algorithms import Jacobi
    from orchestrator.core.execution import Execution
    from orchestrator.core.system import System
    ex = Execution(System(fmus={}), Jacobi(), 0.0, STOP, H, time_grid="nanoseconds")
    for k in (0, 1, 7, 4999, 14999):
        assert ex.time_of(k) == k * 1_000_000 / 1e9
        assert ex.step_of(k) == (k + 1) * 1_000_000 / 1e9 - k * 1_000_000 / 1e9
    steps = {ex.step_of(k) for k in range(N)}
    assert len(steps) > 1 and all(abs(s - H) < 2e-15 for s in steps)


# --- fmpy's SSP runner --------------------------------------------------------------------------
@pytest.mark.parametrize("name", STRATEGIES)
def test_fmpy_ssp_matches_our_jacobi_master(exported, tmp_path, fmu_dir, name):
    theirs = run_fmpy_ssp(exported[name]["ssp"], STOP, H)  # after steps 0..N-1
    assert len(theirs) == N
    mine = ours(tmp_path, fmu_dir, name, initial_inputs="zero")
    assert np.max(np.abs(theirs - mine[1:])) < TOL
    default = ours(tmp_path, fmu_dir, name)
    assert np.max(np.abs(default - mine)) > 1e-6  # the zero start is a real difference


def _fmpy_is_0332():
    import fmpy
    if fmpy.__version__ != "0.3.32":
        pytest.skip(f"documents fmpy 0.3.32's SSP runner; this is fmpy {fmpy.__version__}")


def test_fmpy_ssp_time_grid_is_a_running_sum(exported):
    """Shown, and worked around above by stop - h/2: the loop runs while t < stop with t += h, so
    2000 steps of 1 ms end just short of 2 s and a 2001st step is taken (15 s gives 15 001);
    every row is stamped with its step's start time."""
    _fmpy_is_0332()
    from fmpy.ssp.simulation import simulate_ssp
    ssp = exported["elasto_static"]["ssp"]
    res = simulate_ssp(ssp, stop_time=2.0, step_size=H, parameter_set=fmpy_ssp_parameter_set(ssp))
    assert len(res) == 2001
    assert res["time"][0] == 0.0
    assert res["time"][2000] != 2000 * H and abs(res["time"][2000] - 2.0) < 1e-9


def test_fmpy_ssp_ignores_parameter_bindings(exported):
    """Without parameter_set, the SSD's bindings are not applied: the plant starts at q = 0."""
    _fmpy_is_0332()
    from fmpy.ssp.simulation import simulate_ssp
    res = simulate_ssp(exported["elasto_static"]["ssp"], stop_time=0.0015, step_size=1e-3)
    assert abs(res["plant.q[1]"][0]) < 0.01  # instead of q_init[1] = 0.172 rad


def test_fmpy_ssp_miswires_an_unconnected_input_connector(exported, tmp_path):
    """Why the export declares only connected inputs: fmpy 0.3.32 feeds a declared but
    unconnected input from the source of the input declared before it."""
    _fmpy_is_0332()
    from fmpy.ssp.simulation import simulate_ssp
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    source = exported["elasto_static"]["ssp"]
    with zipfile.ZipFile(source) as z:
        members = {n: z.read(n) for n in z.namelist()}
    ssd = etree.fromstring(members["SystemStructure.ssd"])
    connectors = ssd.find(".//ssd:Component[@name='plant']/ssd:Connectors", ns)
    extra = etree.SubElement(connectors, f"{{{ns['ssd']}}}Connector", name="f_ext[1]", kind="input")
    etree.SubElement(extra, f"{{{ns['ssc']}}}Real")
    members["SystemStructure.ssd"] = etree.tostring(ssd, xml_declaration=True, encoding="UTF-8")
    modified = tmp_path / "unconnected.ssp"
    with zipfile.ZipFile(modified, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    res = simulate_ssp(str(modified), stop_time=0.01 - H / 2, step_size=H,
                       parameter_set=fmpy_ssp_parameter_set(source))
    assert np.any(res["plant.f_ext[1]"] != 0.0)  # it should have stayed at its start value 0
    np.testing.assert_array_equal(res["plant.f_ext[1]"], res["pid.zeta_m[3]"])


# --- fmu-manipulation-toolbox container -----------------------------------------------------------
@pytest.mark.parametrize("name", STRATEGIES)
def test_fmu_container_matches_our_jacobi_master(tmp_path, fmu_dir, name):
    container = build_container(tmp_path, resolve(jacobi_scenario(name), fmu_dir), f"cdpr_{name}", H)
    theirs = run_container(container, STOP, H)
    mine = ours(tmp_path, fmu_dir, name)
    assert theirs.shape == mine.shape
    assert np.max(np.abs(theirs - mine)) < TOL


# --- OMSimulator -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def omsimulator():
    if not OMSIMULATOR.is_file():
        pytest.skip(f"OMSimulator not at hand: {OMSIMULATOR} (shared/ beside the clone)")
    return OMSIMULATOR


def _ssd(ssp_path) -> bytes:
    with zipfile.ZipFile(ssp_path) as z:
        return z.read("SystemStructure.ssd")


@pytest.mark.parametrize("name", ("rigid",) + STRATEGIES)
def test_omsimulator_runs_the_exported_ssp_as_our_gauss_seidel_master(omsimulator, exported,
                                                                      tmp_path, fmu_dir, name):
    """The paper scenario exported as it is (Gauss-Seidel, 15 s at 1 ms) runs unchanged in
    OMSimulator, in an empty environment, and gives our Gauss-Seidel trajectory. Except for
    the rigid one it is, byte for byte, the file that libcosim and fmpy's SSP runner ran above."""
    scenario = load_scenario(paper_scenario_dir() / f"{name}.toml")
    assert scenario.simulation.algorithm == "gauss-seidel"
    written = export(scenario, tmp_path / "export", fmu_dir)
    if name in exported:
        assert _ssd(written["ssp"]) == _ssd(exported[name]["ssp"])
    theirs = run_omsimulator(written["ssp"], STOP, H, tmp_path / "oms")
    summary = run_scenario(scenario, tmp_path / "ours", fmu_dir, progress=False)
    assert summary["status"] == "completed", summary["error"]
    mine = Results.from_csv(summary["results_csv"]).vector("plant", "x")
    assert theirs.shape == mine.shape == (N + 1, 3)
    assert np.max(np.abs(theirs - mine)) < TOL
    # The coupling is what matches: our Jacobi run of the same system is 1e-5 m off and more.
    if name != "rigid":  # unstable under Jacobi
        assert np.max(np.abs(theirs - ours(tmp_path, fmu_dir, name))) > 1e-5


def _omsimulator_log(tool, ssp, workdir: Path) -> str:
    """What OMSimulator prints running ``ssp`` for 10 ms."""
    workdir.mkdir()
    proc = subprocess.run([str(tool), "--stopTime=0.01", f"--resultFile={workdir / 'r.mat'}",
                           f"--tempDir={workdir / 'temp'}", str(ssp)], capture_output=True,
                          text=True, env={}, cwd=workdir, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout + proc.stderr


def _without_initial_dependencies(ssp: Path, out: Path) -> Path:
    """A copy of ``ssp`` whose FMUs' InitialUnknowns declare no dependencies attribute."""
    import io
    import re
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for name in src.namelist():
            data = src.read(name)
            if name.endswith(".fmu"):
                buf = io.BytesIO()
                with zipfile.ZipFile(io.BytesIO(data)) as fin, zipfile.ZipFile(buf, "w") as fout:
                    for item in fin.namelist():
                        member = fin.read(item)
                        if item == "modelDescription.xml":
                            head, tail = member.decode().split("<InitialUnknowns>")
                            tail = re.sub(r' dependencies="[^"]*"', "", tail)
                            member = f"{head}<InitialUnknowns>{tail}".encode()
                        fout.writestr(item, member)
                data = buf.getvalue()
            dst.writestr(name, data)
    return out


def test_omsimulator_sees_no_algebraic_loop(omsimulator, exported, tmp_path):
    """With every InitialUnknown's real dependencies declared, OMSimulator finds no loop at
    initialization; with none declared ("depends on every known") it builds one between plant
    and PID, as the exported FMUs used to make it do."""
    ssp = Path(exported["elasto_static"]["ssp"])
    assert "Alg. loop" not in _omsimulator_log(omsimulator, ssp, tmp_path / "declared")
    undeclared = _without_initial_dependencies(ssp, tmp_path / "undeclared.ssp")
    log = _omsimulator_log(omsimulator, undeclared, tmp_path / "undeclared")
    assert "Alg. loop (size 9/45)" in log and "plant" in log and "pid" in log


# --- the rigid gains under Jacobi -----------------------------------------------------------------
def test_libcosim_also_diverges_with_the_rigid_gains(tmp_path, fmu_dir):
    written = export(jacobi_scenario("rigid", stop=1.0), tmp_path / "rigid", fmu_dir)
    ok, _ = run_libcosim(Path(written["osp"]).parent, 1000)
    assert not ok  # the plant refuses the step when the EE leaves the workspace, as in ours
    summary = run_scenario(jacobi_scenario("rigid", stop=1.0), tmp_path / "ours", fmu_dir,
                           progress=False)
    assert summary["status"] == "failed"


# --- a C master, with no Python in the host ------------------------------------------------------
def _c_master_system(run, workdir: Path, stop: float) -> Path:
    return c_master_system(run, workdir, stop, H)


def test_c_master_with_an_empty_environment_matches_our_jacobi_master(c_master, tmp_path, fmu_dir):
    """All three FMUs in a C host started with ``env -i PATH=/usr/bin:/bin``: no Python in the
    process until the FMUs' own binary loads it, nothing from this repository or the virtual
    environment on any path. 15 s of the elasto-static scenario at 1 ms under Jacobi coupling."""
    workdir = tmp_path / "bare_host"
    workdir.mkdir()
    system = _c_master_system(resolve(jacobi_scenario("elasto_static"), fmu_dir), workdir, STOP)
    csv = workdir / "x.csv"
    proc = subprocess.run([str(c_master), str(system), str(csv)], capture_output=True, text=True,
                          env=BARE_ENV, cwd=workdir, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    theirs = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(theirs[:, 0], (np.arange(N) + 1) * H, rtol=0, atol=1e-12)
    mine = ours(tmp_path, fmu_dir, "elasto_static")
    assert theirs.shape == (N, 4) and mine.shape == (N + 1, 3)
    assert np.max(np.abs(theirs[:, 1:] - mine[1:])) < TOL


def libpython():
    name = sysconfig.get_config_var("INSTSONAME") or ""
    path = Path(sysconfig.get_config_var("LIBDIR") or "") / name
    return path if ".so" in name and path.exists() else None


def test_c_master_with_libpython_preloaded(c_master, tmp_path, fmu_dir):
    """A C host that preloads libpython (as the README once asked) has the Python C API in its
    global scope but no interpreter: the FMUs start it, with its home, and run as without."""
    lib = libpython()
    if lib is None:
        pytest.skip("this Python has no shared libpython to preload")
    workdir = tmp_path / "preloaded"
    workdir.mkdir()
    stop = 1.0
    system = _c_master_system(resolve(jacobi_scenario("elasto_static", stop=stop), fmu_dir),
                              workdir, stop)
    csv = workdir / "x.csv"
    proc = subprocess.run([str(c_master), str(system), str(csv)], capture_output=True, text=True,
                          env={**BARE_ENV, "LD_PRELOAD": str(lib)}, cwd=workdir, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    theirs = np.loadtxt(csv, delimiter=",", skiprows=1)
    mine = ours(tmp_path, fmu_dir, "elasto_static", stop=stop)
    assert np.max(np.abs(theirs[:, 1:] - mine[1:])) < TOL
