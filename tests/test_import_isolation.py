"""An FMU leaves nothing in its host's import state (issue 27, item 1).

The front end imports an FMU's package (``resources/_<module>_<fingerprint>/``) from its folder
alone: no folder of the FMU on ``sys.path`` or in ``sys.path_importer_cache``, no finder left in
``sys.meta_path``, and once the last instance of a build is freed, none of its modules in
``sys.modules``. Seen from a Python host (fmpy, in a process of its own) and from a C host with
no Python of its own (``tests/c_host/import_state_host.c``, which reads the interpreter the FMUs
started through its C API); and two builds of the plant from different source, loaded in one
process, each compute with their own code.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from c_hosts import BARE_ENV, compile_c_host
from components.build import FMUS

REPO = Path(__file__).resolve().parents[1]
NAMES = tuple(FMUS)


@pytest.fixture(scope="module")
def paths(fmu_dir):
    return {n: str(fmu_dir / f"{n}.fmu") for n in NAMES}


def traces(state: dict, folders=()) -> dict:
    """What an import state holds of the FMUs: sys.path entries and path-cache keys in an FMU's
    folders (``folders``, or any ``resources`` folder), modules of an FMU package
    (``_cdpr_...``), and finders of the front end."""
    def fmu_folder(path):
        return "resources" in Path(path).parts or any(path.startswith(str(f)) for f in folders)
    return {"path": [p for p in state["path"] if fmu_folder(p)],
            "modules": [m for m in state["modules"] if m.startswith("_cdpr_")],
            "meta_path": [f for f in state["meta_path"] if "pyfmu" in f.lower() or "resources" in f],
            "cache": [k for k in state["cache"] if fmu_folder(k)]}


def assert_left_as_before(before: dict, after: dict, folders=()) -> None:
    """``after`` holds nothing of the FMUs, and sys.path and sys.meta_path are as ``before``."""
    assert traces(after, folders) == NOTHING, traces(after, folders)
    assert after["path"] == before["path"]
    assert after["meta_path"] == before["meta_path"]


NOTHING = {"path": [], "modules": [], "meta_path": [], "cache": []}

SNAPSHOT = """
import json, sys


def snapshot():
    return {"path": list(sys.path), "modules": sorted(sys.modules),
            "meta_path": [repr(f) for f in sys.meta_path],
            "cache": sorted(k for k in sys.path_importer_cache if isinstance(k, str))}
"""


def test_three_simulations_of_each_fmu_leave_nothing_in_a_python_host(paths, tmp_path):
    """fmpy.simulate_fmu (unzips into a temporary folder, deletes it after) three times per
    FMU: sys.path, the FMU modules, the finders and the path cache are as before. While an
    instance lives its package is imported (so the check is not vacuous), and it stays while a
    second instance of the same build lives on."""
    script = SNAPSHOT + textwrap.dedent(f"""
        from fmpy import extract, read_model_description, simulate_fmu
        from fmpy.fmi2 import FMU2Slave
        paths = {paths!r}
        simulate_fmu(paths["CdprPid"], stop_time=0.002, step_size=1e-3)  # fmpy's own imports
        before = snapshot()
        for name, path in paths.items():
            for _ in range(3):
                simulate_fmu(path, stop_time=0.002, step_size=1e-3)
        after = snapshot()
        md = read_model_description(paths["CdprPid"])
        unzipped = extract(paths["CdprPid"])
        def pid(k):
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier="CdprPid",
                            instanceName=f"pid{{k}}")
            fmu.instantiate()
            return fmu
        first, second = pid(1), pid(2)
        live = snapshot()
        first.freeInstance()
        one_left = snapshot()
        second.setupExperiment(startTime=0.0)
        second.enterInitializationMode()
        second.exitInitializationMode()
        second.doStep(0.0, 1e-3)
        second.terminate()
        second.freeInstance()
        print("RESULT " + json.dumps({{"before": before, "after": after, "live": live,
                                      "one_left": one_left, "last": snapshot(),
                                      "unzipped": str(unzipped)}}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")][-1]
    seen = json.loads(line[len("RESULT "):])
    before = seen["before"]
    assert traces(before) == NOTHING, traces(before)  # the warm-up left nothing either
    assert_left_as_before(before, seen["after"])
    pid_modules = [m for m in seen["live"]["modules"] if m.startswith("_cdpr_pid_")]
    assert any(m.endswith(".cdpr_pid") for m in pid_modules), seen["live"]["modules"]
    assert seen["live"]["path"] == before["path"]  # importable by the FMU alone, even now
    assert set(pid_modules) <= set(seen["one_left"]["modules"])  # the second still uses them
    assert_left_as_before(before, seen["last"], [seen["unzipped"]])


@pytest.fixture(scope="module")
def import_state_host(tmp_path_factory):
    out = compile_c_host("import_state_host", tmp_path_factory.mktemp("import_state_host"))
    if out is None:
        pytest.skip("no C compiler on this machine")
    return out


def host_instances(paths: dict, workdir: Path) -> list[str]:
    """NAME,LIBRARY,RESOURCE_URI,GUID of each FMU, unzipped into ``workdir``."""
    from fmpy import extract, read_model_description
    out = []
    for name, path in paths.items():
        md = read_model_description(path)
        unzipped = Path(extract(path, unzipdir=str(workdir / name)))
        library = unzipped / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        out.append(f"{name},{library},{(unzipped / 'resources').as_uri()},{md.guid}")
    return out


def test_three_cycles_of_each_fmu_on_threads_leave_nothing_in_a_c_host(paths, tmp_path,
                                                                      import_state_host):
    """The C host with no Python of its own: after a first cycle (Python starts in it), three
    more cycles of each FMU, each two instances instantiated and freed on two threads at the
    same moment, leave the interpreter's import state as it was; none of it names an FMU."""
    workdir = tmp_path / "host"
    workdir.mkdir()
    proc = subprocess.run([str(import_state_host), "3", "2", *host_instances(paths, workdir)],
                          capture_output=True, text=True, env=BARE_ENV, cwd=workdir, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    seen = {line.split(" ", 1)[0]: json.loads(line.split(" ", 1)[1])
            for line in proc.stdout.splitlines() if line.split(" ", 1)[0] in ("BEFORE", "LIVE", "AFTER")}
    before, live, after = seen["BEFORE"], seen["LIVE"], seen["AFTER"]
    assert traces(before, [workdir]) == NOTHING, traces(before, [workdir])
    assert any(m.startswith("_cdpr_reference_") for m in live["modules"]), live["modules"]
    assert_left_as_before(before, after, [workdir])


def test_two_builds_of_the_plant_in_one_process_each_run_their_own_code(paths, tmp_path):
    """The plant built from the repository and from a copy whose cable stiffness is doubled,
    both live in one process (and then one after the other): each computes with its own code."""
    copy = tmp_path / "src"
    shutil.copytree(REPO / "components", copy / "components",
                    ignore=shutil.ignore_patterns("__pycache__"))
    params_py = copy / "components" / "physics" / "params.py"
    text = params_py.read_text()
    marked = text.replace("return young_modulus * math.pi * (0.5 * diameter) ** 2",
                          "return 2.0 * young_modulus * math.pi * (0.5 * diameter) ** 2")
    assert marked != text
    params_py.write_text(marked)
    out = tmp_path / "marked"
    proc = subprocess.run([sys.executable, "-m", "components.build", "--out", str(out)],
                          capture_output=True, text=True, cwd=copy, timeout=300)
    assert proc.returncode == 0, proc.stderr
    script = textwrap.dedent(f"""
        import json
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        def es(path, name, free=True):
            md = read_model_description(path)
            vr = {{v.name: v.valueReference for v in md.modelVariables}}["ES"]
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                            modelIdentifier="CdprPlant", instanceName=name)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            value = fmu.getReal([vr])[0]
            if free:
                fmu.terminate()
                fmu.freeInstance()
            return value
        together = [es({paths["CdprPlant"]!r}, "original", False),
                    es({str(out / "CdprPlant.fmu")!r}, "marked", False)]
        apart = [es({str(out / "CdprPlant.fmu")!r}, "marked"), es({paths["CdprPlant"]!r}, "original")]
        print("RESULT " + json.dumps({{"together": together, "apart": apart}}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")][-1]
    seen = json.loads(line[len("RESULT "):])
    original, doubled = seen["together"]
    assert doubled == pytest.approx(2.0 * original, rel=1e-15), seen
    assert seen["apart"] == [doubled, original], seen


#: Thread A instantiates and frees an FMU over and over (its finder goes on sys.meta_path and
#: off again); thread B meanwhile imports modules of a folder on sys.path, each one anew.
_IMPORTS_BESIDE_AN_FMU = """
import importlib, json, os, sys, tempfile, threading, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
sys.setswitchinterval(1e-6)  # switch threads as often as possible
folder = tempfile.mkdtemp()
for k in range(200):
    with open(os.path.join(folder, f"beside{k}.py"), "w") as f:
        f.write("x = 1\\n")
sys.path.insert(0, folder)
unzip = extract(sys.argv[1])
md = read_model_description(unzip)
wanted, finished = int(sys.argv[2]), threading.Event()
missed, done = [], [0]
def fmus():
    while not finished.is_set():
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="a")
        s.instantiate()
        s.freeInstance()
def imports():
    while done[0] < wanted:
        name = f"beside{done[0] % 200}"
        sys.modules.pop(name, None)
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            missed.append(str(exc))
        done[0] += 1
    finished.set()
threads = [threading.Thread(target=fmus), threading.Thread(target=imports)]
for t in threads: t.start()
for t in threads: t.join()
print(json.dumps({"imports": done[0], "missed": missed}))
"""


def test_another_threads_imports_never_miss_while_fmus_come_and_go(paths, tmp_path):
    """The finder goes on and off sys.meta_path by a new list each time, never by changing the
    list in place: an import on another thread iterates the list it started with, and an
    insertion or removal under that iteration made it skip the path finder (8 of 40 464
    imports of plain modules failed with the finder inserted and removed in place; 40 000 here,
    none may fail)."""
    proc = subprocess.run([sys.executable, "-c", _IMPORTS_BESIDE_AN_FMU, paths["CdprPid"],
                           "40000"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(proc.stdout.splitlines()[-1])
    assert result["imports"] == 40000 and result["missed"] == [], result["missed"][:3]


_CYCLES_AND_COUNT = """
import gc, json, sys, types
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
unzip = extract(sys.argv[1])
md = read_model_description(unzip)
def alive():
    gc.collect()
    return sum(1 for o in gc.get_objects()
               if isinstance(o, types.ModuleType) and o.__name__.startswith("_cdpr_"))
counts = []
for cycle in range(int(sys.argv[2])):
    s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="a")
    s.instantiate()
    s.freeInstance()
    counts.append(alive())
print(json.dumps(counts))
"""


def test_a_freed_package_is_released_not_only_forgotten(paths, tmp_path):
    """After each instantiate/free cycle no module object of the FMU's package is alive (not
    merely out of sys.modules): a package left referenced grew a study worker by 0.5 MB a cycle
    (18 module objects a cycle of CdprPlant before the fix)."""
    proc = subprocess.run([sys.executable, "-c", _CYCLES_AND_COUNT, paths["CdprPlant"], "5"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.splitlines()[-1]) == [0] * 5
