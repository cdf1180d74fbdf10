"""Tier 3: the built FMUs, through fmpy's FMU2Slave and fmpy's own simulate_fmu."""
from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from ctypes import byref

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu

from components.build import FMUS, package_name, source_fingerprint
from components.physics import plant as plant_physics
from components.physics import reference as reference_physics
from orchestrator.compliance import check_fmu

ALL = ("CdprReference", "CdprPid", "CdprPlant", "CdprEstimator", "CdprCablePlant")
PLANTS = ("CdprPlant", "CdprCablePlant")
REPO = Path(__file__).resolve().parents[1]


def _shared_callbacks():
    """One logger for all instances, routing by instance name: fmpy's varargs proxy keeps a
    single Python logger per process."""
    if Raw.callbacks is None:
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, cat, msg: Raw.by_name[inst.decode()].log.append(
                (status, msg.decode())))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
        Raw.callbacks = cb
    return Raw.callbacks


class Raw:
    """One FMU instance driven through fmpy's FMU2Slave, with its log collected."""

    _dirs: dict = {}
    by_name: dict = {}
    callbacks = None

    def __init__(self, path, name):
        self.md = read_model_description(str(path))
        if str(path) not in Raw._dirs:
            Raw._dirs[str(path)] = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = []
        Raw.by_name[name] = self
        self.cb = _shared_callbacks()
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=Raw._dirs[str(path)],
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self.cb, loggingOn=True)

    def init(self, **values):
        self.fmu.setupExperiment(startTime=0.0)
        self.set(values)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def set(self, values):
        for name, value in values.items():
            var = next(v for v in self.md.modelVariables if v.name == name)
            if var.type in ("Integer", "Enumeration"):
                self.fmu.setInteger([var.valueReference], [value])
            elif var.type == "Boolean":
                self.fmu.setBoolean([var.valueReference], [value])
            else:
                self.fmu.setReal([var.valueReference], [value])

    def get(self, *names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def close(self):
        try:
            self.fmu.terminate()
        except FMICallException:  # not allowed in the error state: free it all the same
            pass
        self.fmu.freeInstance()


def vec(name):
    return [f"{name}[{i}]" for i in (1, 2, 3)]


@pytest.fixture(scope="module")
def paths(fmu_dir):
    return {n: fmu_dir / f"{n}.fmu" for n in ALL}


# --- compliance ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALL)
def test_validate_fmu_reports_no_problem(paths, name):
    assert validate_fmu(str(paths[name])) == []
    assert check_fmu(paths[name]) == []


@pytest.mark.parametrize("name", ALL)
def test_model_description_declares_units_bounds_and_experiment(paths, name):
    md = read_model_description(str(paths[name]))
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, v.name
    assert md.defaultExperiment.startTime == "0.0"
    assert float(md.defaultExperiment.stopTime) == 15.0
    assert float(md.defaultExperiment.stepSize) == 1e-3
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    if "m" in by_name:
        assert float(by_name["m"].min) > 0.0
        assert float(by_name["r[1]"].min) > 0.0
    if name == "CdprReference":  # an Enumeration whose item values are physics.reference's
        model = by_name["model"]
        assert (model.type, model.min, model.max, model.start) == ("Enumeration", "0", "3", "0")
        assert [(item.name, int(item.value)) for item in model.declaredType.items] == \
            [(m, reference_physics.REFERENCE_MODELS.index(m)) for m in reference_physics.REFERENCE_MODELS]


def test_check_reports_a_broken_fmu(tmp_path):
    bad = tmp_path / "broken.fmu"
    bad.write_bytes(b"not a zip file")
    assert [(f.rule, f.message) for f in check_fmu(bad)] == [
        ("fmi2.archive", "broken.fmu: not an FMU (the file is not a ZIP archive)")]
    assert [(f.rule, f.message) for f in check_fmu(tmp_path / "missing.fmu")] == [
        ("fmi2.archive", "missing.fmu: file does not exist")]


# --- life cycle ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ALL)
def test_lifecycle_100_steps(paths, name):
    fmu = Raw(paths[name], f"{name}_life").init()
    for k in range(100):
        fmu.fmu.doStep(k * 1e-3, 1e-3)
    out = fmu.get(*[u.variable.name for u in fmu.md.outputs if u.variable.type == "Real"])
    assert np.all(np.isfinite(out))
    fmu.close()


def _closed_loop(fmus, n, h=1e-3, tag=""):
    """The CDPR loop written out by hand over raw FMU calls (Gauss-Seidel at each point)."""
    ref, pid, plant = fmus
    ref.init(model=1)
    q0 = ref.get(*vec("q_ref"))
    pid.init()
    plant.init(**dict(zip(vec("q_init"), q0)), **dict(zip(vec("l0"), ref.get(*vec("l0")))))
    rows = []
    for k in range(n):
        pid.fmu.setReal([pid.vr[v] for v in vec("q_ref") + vec("qd_ref") + vec("zeta_ff")],
                        ref.get(*vec("q_ref"), *vec("qd_ref"), *vec("zeta_rg")))
        pid.fmu.setReal([pid.vr[v] for v in vec("q_m") + vec("qd_m")], plant.get(*vec("q"), *vec("qd")))
        plant.fmu.setReal([plant.vr[v] for v in vec("zeta")], pid.get(*vec("zeta_m")))
        for f in fmus:
            f.fmu.doStep(k * h, h)
        rows.append(plant.get(*vec("x"), *vec("q")))
    return np.array(rows)


@pytest.mark.parametrize("plant", PLANTS)
def test_two_instances_of_each_fmu_in_one_process(paths, plant):
    first = [Raw(paths[n], f"{n}_a") for n in ("CdprReference", "CdprPid", plant)]
    second = [Raw(paths[n], f"{n}_b") for n in ("CdprReference", "CdprPid", plant)]
    a = _closed_loop(first, 100)
    b = _closed_loop(second, 100)
    np.testing.assert_array_equal(a, b)  # independent instances, same answer
    assert np.ptp(a[:, 2]) > 0.0  # and the loop actually moved
    for f in first + second:
        f.close()


@pytest.mark.parametrize("plant", PLANTS)
def test_reset_repeats_bit_for_bit(paths, plant):
    fmus = [Raw(paths[n], f"{n}_reset") for n in ("CdprReference", "CdprPid", plant)]
    a = _closed_loop(fmus, 100)
    for f in fmus:
        f.fmu.reset()
    b = _closed_loop(fmus, 100)
    np.testing.assert_array_equal(a, b)
    for f in fmus:
        f.close()


def test_variable_step_sizes_match_the_physics(paths, robot):
    plant = Raw(paths["CdprPlant"], "plant_var").init()
    torques = [6.0, 1.7, 3.4]
    plant.set(dict(zip(vec("zeta"), torques)))
    y = plant_physics.rest_state(np.zeros(3), robot)
    u = np.concatenate([torques, np.zeros(3)])
    t = 0.0
    for h in (1e-3, 2.5e-3, 4e-4, 1e-3, 7.3e-3, 1e-5, 3e-3):
        plant.fmu.doStep(t, h)
        y = plant_physics.integrate(plant_physics.plant_rhs, t, y, h, u, robot, 1e-3)
        t += h
        np.testing.assert_allclose(plant.get(*vec("x"), *vec("q")), np.r_[y[0:3], y[6:9]],
                                   rtol=0, atol=1e-13)
    plant.close()


@pytest.mark.parametrize("name, values", [("CdprPlant", {"zeta[1]": 6.0}),
                                          ("CdprPid", {"q_ref[1]": 0.01}),
                                          ("CdprReference", {})])
def test_get_set_and_serialized_state_are_bit_identical(paths, name, values):
    init = {"model": 2} if name == "CdprReference" else {}
    fmu = Raw(paths[name], f"{name}_state").init(**init)
    fmu.set(values)
    outputs = [u.variable.name for u in fmu.md.outputs if u.variable.type == "Real"]
    flags = [fmu.vr[u.variable.name] for u in fmu.md.outputs if u.variable.type == "Boolean"]
    for k in range(20):
        fmu.fmu.doStep(k * 1e-3, 1e-3)
    state = fmu.fmu.getFMUstate()
    blob = fmu.fmu.serializeFMUstate(state)

    def run():
        rows = []
        for k in range(20, 120):
            fmu.fmu.doStep(k * 1e-3, 1e-3)
            rows.append((fmu.get(*outputs), fmu.fmu.getBoolean(flags) if flags else []))
        return rows

    first = run()
    fmu.fmu.setFMUstate(state)
    second = run()
    fmu.fmu.setFMUstate(fmu.fmu.deSerializeFMUstate(blob))
    third = run()
    assert first == second == third
    fmu.fmu.freeFMUstate(state)
    fmu.close()


# --- bad input -----------------------------------------------------------------------------
def _status(exc_info):
    return exc_info.value.args[0]


def test_bad_input_is_refused_with_fmi2_error_and_a_named_message(paths):
    """FMI 2.0: a refused call returns fmi2Error and the instance is in the error state, which
    fmi2SetFMUstate (or fmi2Reset) leaves. Nothing of a refused fmi2SetReal is applied."""
    plant = Raw(paths["CdprPlant"], "plant_bad").init()
    start = plant.fmu.getFMUstate()
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):
        plant.fmu.setReal([plant.vr["zeta[2]"], plant.vr["zeta[3]"]], [1.25, float("nan")])
    assert any(s == 3 and "fmi2SetReal" in m and "zeta[3]" in m and "nan" in m for s, m in plant.log)
    with pytest.raises(FMICallException, match="error"):
        plant.fmu.doStep(0.0, 1e-3)  # the error state allows no step ...
    assert any("fmi2DoStep refused in state 'error'" in m for _, m in plant.log)
    plant.fmu.setFMUstate(start)  # ... until a state is restored
    zeta2 = float(next(v.start for v in plant.md.modelVariables if v.name == "zeta[2]"))
    assert plant.get("zeta[2]") == [zeta2]  # the valid value before the NaN was not applied
    for t, h, text in ((0.0, 0.0, "communicationStepSize 0 s"), (0.0, -1.0, "communicationStepSize -1 s"),
                       (0.25, 1e-3, "is not the FMU's time 0 s")):
        plant.log.clear()
        with pytest.raises(FMICallException, match="error"):
            plant.fmu.doStep(t, h)
        assert any(text in m for _, m in plant.log), plant.log
        plant.fmu.setFMUstate(start)
    plant.fmu.setReal([plant.vr["zeta[3]"]], [3.4])
    plant.fmu.doStep(0.0, 1e-3)  # still alive and usable
    plant.fmu.freeFMUstate(start)
    plant.close()


@pytest.mark.parametrize("values, text", [({"m": -2.0}, "m = -2.0"), ({"r[3]": 0.0}, "r[3] = 0.0"),
                                          ({"b[2,1]": 0.0, "b[2,2]": 0.0, "b[3,1]": -2.0, "b[3,2]": 2.0},
                                           "collinear")])
def test_bad_parameter_fails_initialization_and_names_it(paths, values, text):
    """A parameter out of range: the slave logs an error-level message naming it, which the C
    front end turns into fmi2Error from fmi2ExitInitializationMode (pythonfmu alone would
    return fmi2OK); the instance is then in the error state."""
    plant = Raw(paths["CdprPlant"], "plant_badparam")
    plant.fmu.setupExperiment(startTime=0.0)
    plant.set(values)
    plant.fmu.enterInitializationMode()
    with pytest.raises(FMICallException, match=r"status 3 \(error\)"):
        plant.fmu.exitInitializationMode()
    assert any(s == 3 and "initialization failed" in m and text in m for s, m in plant.log)
    with pytest.raises(FMICallException, match="error"):
        plant.fmu.doStep(0.0, 1e-3)  # the error state
    plant.close()


def test_leaving_the_workspace_is_refused(paths):
    plant = Raw(paths["CdprPlant"], "plant_fly").init()
    plant.set({"f_ext[3]": 5000.0})
    with pytest.raises(FMICallException, match="discard"):
        for k in range(5000):
            plant.fmu.doStep(k * 1e-3, 1e-3)
    assert any("left the region below the exit points" in m for _, m in plant.log)
    plant.close()


# --- a second master: fmpy.simulate_fmu ------------------------------------------------------
def _plant_alone(path, start_values=None):
    """fmpy's simulate_fmu of CdprPlant.fmu alone for 1 s, as any tool's first run: the
    results (name -> array) and the FMU's warnings. In a fresh interpreter: fmpy's varargs
    logger proxy keeps one Python logger per process, and the logger given here would be left
    dangling for the instances of the other tests (see _shared_callbacks)."""
    script = textwrap.dedent(f"""
        import json
        from fmpy import simulate_fmu
        warnings = []

        def logger(_component, _instance, status, _category, message):
            if status == 1:  # fmi2Warning
                warnings.append(message.decode())
        res = simulate_fmu({str(path)!r}, stop_time=1.0, start_values={start_values or {}!r},
                           logger=logger)
        print(json.dumps([{{n: res[n].tolist() for n in res.dtype.names}}, warnings]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    series, warnings = json.loads(proc.stdout.strip().splitlines()[-1])
    return {n: np.array(v) for n, v in series.items()}, warnings


def test_the_plant_alone_with_its_default_inputs_stands_still(paths):
    md = read_model_description(str(paths["CdprPlant"]))
    start = {v.name: float(v.start) for v in md.modelVariables if v.start is not None}
    res, warnings = _plant_alone(paths["CdprPlant"])
    assert warnings == []
    x = np.column_stack([res[n] for n in vec("x")])
    v = np.column_stack([res[n] for n in vec("v")])
    assert np.abs(x - x[0]).max() < 1e-9 and np.abs(v).max() < 1e-9
    # at rest by the statics, computed here: the tensions balance the weight at x(0) and the
    # default torques are r tau, so no winch turns
    tau = np.array([res[f"tau[{i}]"][0] for i in (1, 2, 3)])
    b = np.array([[start[f"b[{i},{j}]"] for j in (1, 2, 3)] for i in (1, 2, 3)])
    u = (b - x[0]) / np.linalg.norm(b - x[0], axis=1)[:, None]
    weight = np.array([0.0, 0.0, -start["m"] * start["g"]])
    np.testing.assert_allclose(u.T @ tau + weight, 0.0, atol=1e-9 * start["m"] * start["g"])
    zeta = np.array([start[f"zeta[{i}]"] for i in (1, 2, 3)])
    r = np.array([start[f"r[{i}]"] for i in (1, 2, 3)])
    np.testing.assert_allclose(zeta, r * tau, rtol=1e-15)
    assert np.all(tau > 0)
    # with zero torques, as before, the same run lets the end-effector fall on slack cables
    res, warnings = _plant_alone(paths["CdprPlant"], {f"zeta[{i}]": 0.0 for i in (1, 2, 3)})
    assert res["x[3]"][-1] < x[0, 2] - 1.0 and any("is slack" in w for w in warnings)


def test_fmpy_simulate_fmu_matches_direct_stepping(paths):
    res = simulate_fmu(str(paths["CdprReference"]), start_time=0.0, stop_time=0.5, step_size=1e-3,
                       start_values={"model": 2}, output=vec("q_ref") + vec("x_model"),
                       output_interval=1e-3)
    ref = Raw(paths["CdprReference"], "ref_direct").init(model=2)
    rows = [ref.get(*vec("q_ref"), *vec("x_model"))]
    for k in range(500):
        ref.fmu.doStep(k * 1e-3, 1e-3)
        rows.append(ref.get(*vec("q_ref"), *vec("x_model")))
    ref.close()
    ours = np.array(rows)
    theirs = np.column_stack([res[n] for n in vec("q_ref") + vec("x_model")])
    assert theirs.shape == ours.shape
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-12)


def test_fmus_run_with_nothing_from_this_repository_or_numpy_importable(paths, tmp_path):
    """Each FMU carries its code: in a process where this repository's packages, pythonfmu and
    numpy cannot be imported, all five FMUs run (fmpy drives them through ctypes alone)."""
    script = textwrap.dedent(f"""
        import sys
        import fmpy.fmi2 as fmi2  # fmpy uses numpy: read and unzip before the import guard
        from fmpy import extract, read_model_description
        fmus = [(name, read_model_description(path), extract(path)) for name, path in
                {dict((k, str(v)) for k, v in paths.items())!r}.items()]
        for m in [m for m in sys.modules if m.split('.')[0] in ('numpy', 'pythonfmu')]:
            del sys.modules[m]
        class Hide:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in ('components', 'orchestrator', 'pythonfmu', 'numpy'):
                    raise ImportError('hidden: ' + name)
                return None
        sys.meta_path.insert(0, Hide())
        own = set()  # the FMU packages, while their instance lives (its free takes them out)
        for name, md, unzipped in fmus:
            fmu = fmi2.FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                                 modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            for k in range(10):
                fmu.doStep(k * 1e-3, 1e-3)
            own |= {{m.split('.')[0] for m in sys.modules if m.startswith('_cdpr_')}}
            fmu.terminate()
            fmu.freeInstance()
        print('ok', sorted(own), [m for m in ('numpy', 'components', 'pythonfmu') if m in sys.modules])
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1]  # after the FMUs' warnings (slack cables)
    assert last.startswith("ok ['_cdpr_"), proc.stdout
    assert all(f"'_{FMUS[n]}_" in last for n in ALL), proc.stdout  # each its own package
    assert last.endswith("[]"), proc.stdout  # none of them was imported
    assert last.count("_cdpr_") == len(ALL)


def _fmu_python_sources(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n).decode() for n in z.namelist()
                if n.startswith("resources/") and n.endswith(".py")}


def test_fmu_code_imports_only_the_standard_library_and_its_own_package(paths):
    """Every import statement of every module an FMU ships, read from the source: standard
    library, relative, or the FMU's own package (pythonfmu's copy included, without its build
    tools); no fallback to an installed pythonfmu."""
    for name, path in paths.items():
        sources = _fmu_python_sources(path)
        own = {n.split("/")[1] for n in sources if n.count("/") >= 2}
        assert len(own) == 1, own  # one package per FMU ...
        (package,) = own
        assert package == package_name(FMUS[name], source_fingerprint())  # ... named apart
        assert [n for n in sources if n.count("/") == 1] == []  # no entry module: the C
        # front end imports the slave itself
        tools = {"builder.py", "csvbuilder.py", "deploy.py", "__main__.py"}
        assert not tools & {m.rsplit("/", 1)[1] for m in sources if "/pythonfmu/" in m}
        for member, text in sources.items():
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.Import):
                    roots = [a.name.split(".")[0] for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    roots = [node.module.split(".")[0]]
                else:
                    continue
                for root in roots:
                    assert root in sys.stdlib_module_names or root == package, (
                        f"{name}: {member} imports {root}")


def test_an_fmu_runs_its_own_code_in_a_host_that_imported_this_repository(tmp_path):
    """A host that has imported the repository's ``components`` loads an FMU built from a
    modified copy of the source (a marker factor in the cable stiffness); the FMU computes
    with its own copy, and its package name differs from the original's."""
    import components
    from components.physics import params as host_params
    copy = tmp_path / "src"
    shutil.copytree(REPO / "components", copy / "components",
                    ignore=shutil.ignore_patterns("__pycache__"))
    params_py = copy / "components" / "physics" / "params.py"
    text = params_py.read_text()
    marked = text.replace("return young_modulus * math.pi * (0.5 * diameter) ** 2",
                          "return 2.0 * young_modulus * math.pi * (0.5 * diameter) ** 2")
    assert marked != text
    params_py.write_text(marked)
    out = tmp_path / "fmus"
    proc = subprocess.run([sys.executable, "-m", "components.build", "--out", str(out)],
                          capture_output=True, text=True, cwd=copy, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "components" in sys.modules and str(REPO) in components.__file__
    md = read_model_description(str(out / "CdprPlant.fmu"))
    es = md.modelVariables[[v.name for v in md.modelVariables].index("ES")].valueReference
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(out / "CdprPlant.fmu")),
                    modelIdentifier="CdprPlant", instanceName="marked")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    value = fmu.getReal([es])[0]
    marked_pkgs = {m.split(".")[0] for m in sys.modules if m.startswith("_cdpr_plant_")}
    fmu.terminate()
    fmu.freeInstance()  # takes the package out of sys.modules (tests/test_import_isolation.py)
    expected = host_params.cable_stiffness_product(host_params.DEFAULT_YOUNG_MODULUS,
                                                   host_params.DEFAULT_CABLE_DIAMETER)
    assert value == pytest.approx(2.0 * expected, rel=1e-15)  # the FMU's code, not the host's
    with zipfile.ZipFile(out / "CdprPlant.fmu") as z:
        table = z.read("resources/fmi2_variables.txt").decode().splitlines()
    (slave,) = [line.split("\t") for line in table if line.startswith("slave\t")]
    assert slave[1].split(".")[0] in marked_pkgs and slave[2] == "CdprPlant"
    assert slave[1].split(".")[0] != package_name("cdpr_plant", source_fingerprint())


def test_build_without_a_c_compiler_ships_pythonfmus_binary(tmp_path, monkeypatch, capsys):
    """No C compiler: the build says so in one line and ships pythonfmu's own binary, with the
    module it loads, which still runs in a Python host."""
    from components import build
    monkeypatch.setattr(shutil, "which", lambda name: None)
    built = build.build_fmus(tmp_path)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no C compiler" in err, err
    with zipfile.ZipFile(built["CdprPid"]) as z:
        assert z.read(build.BINARY_KIND_MEMBER) == b"pythonfmu"
        assert "resources/slavemodule.txt" in z.namelist()
    result = simulate_fmu(str(built["CdprPid"]), stop_time=0.01, step_size=1e-3)
    assert len(result) == 11


FMI2_CS_FUNCTIONS = (
    "fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate fmi2FreeInstance "
    "fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2Terminate "
    "fmi2Reset fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal "
    "fmi2SetInteger fmi2SetBoolean fmi2SetString fmi2GetFMUstate fmi2SetFMUstate "
    "fmi2FreeFMUstate fmi2SerializedFMUstateSize fmi2SerializeFMUstate fmi2DeSerializeFMUstate "
    "fmi2GetDirectionalDerivative fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives "
    "fmi2DoStep fmi2CancelStep fmi2GetStatus fmi2GetRealStatus fmi2GetIntegerStatus "
    "fmi2GetBooleanStatus fmi2GetStringStatus").split()


def test_fmus_carry_the_front_end_only(paths, tmp_path):
    """The default build (a C compiler is at hand here): our front end as the one binary (and
    its Windows build where mingw-w64 is found, see test_windows.py),
    exporting every function of FMI 2.0 co-simulation; neither pythonfmu's binaries nor the
    module they load."""
    import ctypes
    from components import build
    for name, path in paths.items():
        with zipfile.ZipFile(path) as z:
            assert z.read(build.BINARY_KIND_MEMBER) == b"loader"
            binaries = [n for n in z.namelist() if n.startswith("binaries/")]
            windows = [f"binaries/win64/{name}.dll"] if build.windows_compiler() else []
            assert sorted(binaries) == [f"binaries/linux64/{name}.so", *windows]  # our front end
            assert "resources/slavemodule.txt" not in z.namelist()
            front_end = z.read(f"binaries/linux64/{name}.so")
        copy = tmp_path / f"{name}.so"
        copy.write_bytes(front_end)
        lib = ctypes.CDLL(str(copy))
        missing = [f for f in FMI2_CS_FUNCTIONS if not hasattr(lib, f)]
        assert missing == []
        lib.fmi2GetVersion.restype = ctypes.c_char_p
        assert lib.fmi2GetVersion() == b"2.0"


def test_repeated_instantiation_keeps_the_entry_modules_namespace_alive(pythonfmu_binary_dir,
                                                                        tmp_path):
    """pythonfmu 0.7's binary (shipped where no C compiler is found) drops one reference to the
    entry module's namespace at every fmi2Instantiate that it never took. The shim compensates:
    after 1 and after 8 instantiations
    the namespace holds the same count, above the references its holders have (a count below
    them means a free while in use, which corrupted the heap at exit before)."""
    script = textwrap.dedent(f"""
        import gc, json, sys
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        path = {str(pythonfmu_binary_dir / 'CdprPid.fmu')!r}
        md = read_model_description(path)
        unzipped = extract(path)
        counts = []
        for k in range(8):
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier='CdprPid',
                            instanceName=f'pid{{k}}')
            fmu.instantiate()
            fmu.freeInstance()
            (shim,) = [m for n, m in sys.modules.items() if n.startswith('cdpr_pid_')]
            namespace = shim.__dict__
            held = sum(sum(1 for x in r if x is namespace) if isinstance(r, list) else 1
                       for r in gc.get_referrers(namespace))  # references, not referrers
            counts.append([sys.getrefcount(namespace) - 1, held])
        print(json.dumps([counts[0], counts[-1]]))
        # Leave before pythonfmu's exit double release (docs/pythonfmu-0.7-defects.md), which
        # can abort at exit whatever the counts were.
        import os
        sys.stdout.flush()
        os._exit(0)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    first, last = json.loads(proc.stdout)
    assert first == last, proc.stdout  # no reference lost per instantiation
    assert last[0] > last[1], proc.stdout  # more references than holders: never freed
