"""The front end owns the values (issue 16): one call into Python per fmi2DoStep, and the same
values as the old path, pythonfmu's binary calling the slave method by method.

The crossings are counted from the Python side, by a profile hook in the host (fmpy) that sees
every frame entered from C into the FMU's own modules; the old path is the build made where no
C compiler is found (PATH empty), which ships pythonfmu's binary.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap


from components import build

REPO = build.HERE.parent

#: A script for a fresh interpreter: helpers to open an FMU with fmpy, by FMU file.
PRELUDE = textwrap.dedent("""
    import json, struct, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def open_fmu(path, name):
        md = read_model_description(path)
        unzipped = extract(path)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate()
        fmu.vr = {v.name: v.valueReference for v in md.modelVariables}
        fmu.outputs = [v.valueReference for v in md.modelVariables
                       if v.causality in ("output", "calculatedParameter") and v.type == "Real"]
        fmu.inputs = [v.valueReference for v in md.modelVariables
                      if v.causality == "input" and v.type == "Real"]
        fmu.unzipped = unzipped
        return fmu
""")


def run(tmp_path, *parts: str) -> dict:
    """Run the prelude and the parts (each dedented) in a fresh interpreter; its last line."""
    script = PRELUDE + "".join(textwrap.dedent(part) for part in parts)
    proc = subprocess.run([sys.executable, "-c", script],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


COUNT_CROSSINGS = """
    import os
    entries = [0]

    def count(frame, event, arg):
        # a Python frame of the FMU's own code whose caller is not: entered from C
        if event == "call" and frame.f_code.co_filename.startswith(root):
            caller = frame.f_back
            if caller is None or not caller.f_code.co_filename.startswith(root):
                entries[0] += 1

    def crossings(call, *args):
        before = entries[0]
        sys.setprofile(count)
        status = call(*args)
        sys.setprofile(None)
        return entries[0] - before, status
"""


def test_one_crossing_into_python_per_do_step(fmu_dir, tmp_path):
    """Plant and PID in a Gauss-Seidel pattern: inputs set, feedthrough output read, step.
    Each fmi2DoStep enters Python once; the sets and the gets of inputs do not enter it; a get of
    the PID's feedthrough output after its inputs changed enters it once; a get of a plant
    output after its torque was set does not (its ModelStructure lists no dependency on it)."""
    result = run(tmp_path, COUNT_CROSSINGS, f"""
        plant = open_fmu({str(fmu_dir / 'CdprPlant.fmu')!r}, "plant")
        pid = open_fmu({str(fmu_dir / 'CdprPid.fmu')!r}, "pid")
        counts = {{"plant_step": [], "pid_step": [], "set": [], "get_input": [], "get_feedthrough": [],
                  "get_output_without_dependency": []}}
        for fmu in (plant, pid):
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        q = [plant.vr[f"q[{{i}}]"] for i in (1, 2, 3)]
        zeta = [plant.vr[f"zeta[{{i}}]"] for i in (1, 2, 3)]
        q_m = [pid.vr[f"q_m[{{i}}]"] for i in (1, 2, 3)]
        zeta_m = [pid.vr[f"zeta_m[{{i}}]"] for i in (1, 2, 3)]
        for k in range(50):
            root = os.path.realpath(pid.unzipped)
            n, _ = crossings(pid.setReal, q_m, plant.getReal(q)); counts["set"].append(n)
            n, _ = crossings(pid.getReal, q_m); counts["get_input"].append(n)
            n, torque = crossings(pid.getReal, zeta_m); counts["get_feedthrough"].append(n)
            root = os.path.realpath(plant.unzipped)
            n, _ = crossings(plant.setReal, zeta, torque); counts["set"].append(n)
            n, _ = crossings(plant.getReal, q); counts["get_output_without_dependency"].append(n)
            n, _ = crossings(plant.doStep, k * 1e-3, 1e-3); counts["plant_step"].append(n)
            root = os.path.realpath(pid.unzipped)
            n, _ = crossings(pid.doStep, k * 1e-3, 1e-3); counts["pid_step"].append(n)
        print(json.dumps({{k: sorted(set(v)) for k, v in counts.items()}}))
    """)
    assert result == {"plant_step": [1], "pid_step": [1], "set": [0], "get_input": [0],
                      "get_feedthrough": [1], "get_output_without_dependency": [0]}


#: A recorded call sequence over the three FMUs: parameters, initialization with reads in it,
#: steps with inputs, an FMU state saved, stepped past and restored, serialized and restored
#: into a fresh instance. Prints every value read, as the exact bits of the doubles.
SEQUENCE = """
    def bits(values):
        return [struct.pack("<d", v).hex() for v in values]

    record = {}
    for kind in ("CdprReference", "CdprPid", "CdprPlant"):
        path = f"{folder}/{kind}.fmu"
        a = open_fmu(path, "a")
        got = []
        a.setupExperiment(startTime=0.0)
        if kind == "CdprReference":
            a.setInteger([a.vr["model"]], [2])
            a.setReal([a.vr["Kp[1]"]], [0.53])
        a.enterInitializationMode()
        got += bits(a.getReal(a.outputs))
        if kind == "CdprPlant":
            a.setReal([a.vr["q_init[1]"]], [0.01])
            got += bits(a.getReal(a.outputs))
        a.exitInitializationMode()
        for k in range(20):
            if a.inputs:
                a.setReal(a.inputs, [0.01 * (k + 1) * (j + 1) for j in range(len(a.inputs))])
            got += bits(a.getReal(a.outputs))
            a.doStep(k * 1e-3, 1e-3)
            got += bits(a.getReal(a.outputs))
        state = a.getFMUstate()
        blob = a.serializeFMUstate(state)
        for k in range(20, 30):
            a.doStep(k * 1e-3, 1e-3)
        got += bits(a.getReal(a.outputs))
        a.setFMUstate(state)
        got += bits(a.getReal(a.outputs))
        a.doStep(20e-3, 1e-3)
        got += bits(a.getReal(a.outputs))
        b = open_fmu(path, "b")
        b.setupExperiment(startTime=0.0)
        b.enterInitializationMode()
        b.exitInitializationMode()
        b.setFMUstate(b.deSerializeFMUstate(blob))
        got += bits(b.getReal(b.outputs))
        b.doStep(20e-3, 1e-3)
        got += bits(b.getReal(b.outputs))
        record[kind] = got
        a.freeFMUstate(state)
        for fmu in (a, b):
            fmu.terminate()
            fmu.freeInstance()
    print(json.dumps(record))
"""


#: pythonfmu's binary releases its Python state twice at process exit (`exit-double-release`,
#: docs/pythonfmu-0.7-defects.md), which sometimes aborts with "corrupted double-linked list"
#: after the record is printed. The old path's process therefore leaves with os._exit, before
#: the exit handlers; the front end's own exit is tested in test_fmu_robustness.py.
LEAVE_BEFORE_EXIT_HANDLERS = """
    import os
    sys.stdout.flush()
    os._exit(0)
"""


def test_values_are_bit_identical_to_the_old_path(fmu_dir, pythonfmu_binary_dir, tmp_path):
    """The recorded sequence gives the same bits through the front end (values held in C, one
    exchange per step) as through pythonfmu's binary (every get and set a call into Python)."""
    new = run(tmp_path, f"folder = {str(fmu_dir)!r}\n", SEQUENCE)
    old = run(tmp_path, f"folder = {str(pythonfmu_binary_dir)!r}\n", SEQUENCE,
              LEAVE_BEFORE_EXIT_HANDLERS)
    for kind in new:
        assert len(new[kind]) > 100
        assert new[kind] == old[kind], kind
