"""The build package (components/build/): the fmi2_variables.txt contract between the build and
the C front end's model_table.c, held by a round trip, and the source fingerprint, which must
cover every file an FMU is built from."""
from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from components.build import FMUS, VARIABLES_MEMBER, fingerprint, variables

REPO = Path(__file__).resolve().parent.parent
NATIVE = REPO / "components" / "native"

#: Loads a variable table with model_table.c and prints what it parsed, one record a line.
PRINT_TABLE_C = r"""
#include <stdio.h>
#include "model_table.h"

int main(int argc, char **argv) {
    static Model m;
    if (argc != 2) return 2;
    model_load(&m, argv[1]);
    printf("loaded\t%d\n", m.loaded);
    printf("guid\t%s\n", m.guid);
    printf("slave\t%s\t%s\n", m.slave_module, m.slave_class);
    for (size_t i = 0; i < m.n_categories; ++i) printf("category\t%s\n", m.categories[i]);
    if (m.has_independent) printf("independent\t%u\n", (unsigned)m.independent_vr);
    for (size_t i = 0; i < m.n_vars; ++i) {
        const Variable *v = &m.vars[i];
        printf("var\t%s\t%u\t%c\t%c\t%s", v->enumeration ? "Enumeration" : type_name(v->type),
               (unsigned)v->vr, v->causality, v->variability, v->name);
        if (v->all_knowns) {
            printf("\tall\n");
        } else {
            printf("\tdeps");
            for (size_t k = 0; k < v->n_deps; ++k) printf("\t%zu", v->deps[k] + 1);
            printf("\n");
        }
    }
    model_free(&m);
    return 0;
}
"""

#: FMI 2.0 causality and variability -> the letters the C side holds (model_table.h).
CAUSALITY = {"parameter": "p", "calculatedParameter": "c", "input": "i", "output": "o",
             "local": "l", "independent": "x"}
VARIABILITY = {"constant": "c", "fixed": "f", "tunable": "t", "discrete": "d", "continuous": "n"}


@pytest.fixture(scope="module")
def print_table(tmp_path_factory):
    """tests' own C program, linked with components/native/model_table.c."""
    import fmpy
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc or gcc) on PATH")
    folder = tmp_path_factory.mktemp("print_table")
    (folder / "print_table.c").write_text(PRINT_TABLE_C)
    out = folder / "print_table"
    proc = subprocess.run([cc, "-O1", "-Wall", "-Wextra", "-I", str(NATIVE), "-I",
                           str(Path(fmpy.__file__).parent / "c-code"), "-o", str(out),
                           str(folder / "print_table.c"), str(NATIVE / "model_table.c")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def parsed(print_table: Path, table: str, folder: Path) -> list[str]:
    """What model_table.c read from ``table``, as print_table prints it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "fmi2_variables.txt").write_text(table)
    proc = subprocess.run([str(print_table), str(folder)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.splitlines()


def expected(fmi2_fmu: Path, slave: tuple[str, str], independent: str | None = None) -> list[str]:
    """The same records from fmpy's reading of the FMU's FMI 2.0 model description (names,
    types, value references, causality, variability, dependencies, log categories), built
    without the build's code."""
    md = read_model_description(str(fmi2_fmu))
    index = {id(v): k for k, v in enumerate(md.modelVariables, 1)}
    deps = {id(o.variable): o.dependencies for o in md.outputs}
    lines = ["loaded\t1", f"guid\t{md.guid}", "slave\t" + "\t".join(slave)]
    lines += [f"category\t{c.name}" for c in md.logCategories]
    if independent is not None:
        lines.append(f"independent\t{independent}")
    for v in md.modelVariables:
        dependencies = deps.get(id(v))
        tail = ("all" if dependencies is None else
                "\t".join(["deps", *(str(index[id(d)]) for d in dependencies)]))
        lines.append("\t".join(["var", v.type, str(v.valueReference), CAUSALITY[v.causality],
                                VARIABILITY[v.variability], v.name, tail]))
    return lines


def slave_of(table: str) -> tuple[str, str]:
    (line,) = [line for line in table.splitlines() if line.startswith("slave\t")]
    return tuple(line.split("\t")[1:])


@pytest.mark.parametrize("name", FMUS)
def test_the_variable_table_round_trips_through_model_table_c(fmu_dir, print_table, tmp_path,
                                                               name):
    """variable_table() of each FMU's description, read by model_table.c, tells what the model
    description tells; the table the build wrote into the FMU is that same table."""
    fmu = fmu_dir / f"{name}.fmu"
    with zipfile.ZipFile(fmu) as z:
        xml, shipped = z.read("modelDescription.xml"), z.read(VARIABLES_MEMBER).decode()
    slave = slave_of(shipped)
    assert slave[1] == name and slave[0].endswith(f".{FMUS[name]}")
    table = variables.variable_table(xml, slave)
    assert table == shipped
    want = expected(fmu, slave)
    assert any("\tdeps" in line for line in want)  # the dependencies are exercised
    assert parsed(print_table, table, tmp_path / "table") == want


@pytest.mark.parametrize("name", FMUS)
def test_the_fmi3_variable_table_names_the_independent_variable(fmu_dir, print_table, tmp_path,
                                                                name):
    """The FMI 3.0 twin's table: the FMI 2.0 records and ``independent``, the value reference
    of the FMI 3.0 description's one independent variable, as model_table.c reads them."""
    fmu3 = fmu_dir / "fmi3" / f"{name}.fmu"
    with zipfile.ZipFile(fmu3) as z:
        table = z.read(VARIABLES_MEMBER).decode()
    md3 = read_model_description(str(fmu3))
    (time,) = [v for v in md3.modelVariables if v.causality == "independent"]
    assert time.name == "time"
    got = parsed(print_table, table, tmp_path / "table")
    assert got == expected(fmu_dir / f"{name}.fmu", slave_of(table), str(time.valueReference))
    names3 = [(v.name, v.valueReference, v.causality) for v in md3.modelVariables if v is not time]
    names2 = [tuple(line.split("\t")[i] for i in (5, 2, 3)) for line in got if line.startswith("var")]
    assert [(n, str(vr), CAUSALITY[c]) for n, vr, c in names3] == names2


def test_an_unknown_line_kind_is_ignored(print_table, tmp_path):
    """The contract's rule for what it does not name: other kinds, or other field counts."""
    table = ("guid\tG\nfuture\tx\ty\nvar\tR\t3\to\tn\ty\nvar\tE\t4\ti\td\tmode\nvar\tR\t5\n"
             "depends\t1\t2\n")
    assert parsed(print_table, table, tmp_path / "t") == [
        "loaded\t1", "guid\tG", "slave\t\t", "var\tReal\t3\to\tn\ty\tdeps\t2",
        "var\tEnumeration\t4\ti\td\tmode\tall"]


def source_tree_files(components: Path) -> set[Path]:
    """Every file of ``components`` an FMU is built from, listed here independently of the
    build: the Python files of the package, the build and the physics, and the C front end;
    not the robot data (which enter the fingerprint as data) or caches."""
    files = {p for p in components.glob("*.py") if p.name != "robot_data.py"}
    files |= set((components / "build").glob("*.py")) | set((components / "physics").glob("*.py"))
    files |= set((components / "native").glob("*.[ch]"))
    return files


def test_touching_any_source_file_makes_the_fmus_stale(fmu_dir, tmp_path, monkeypatch):
    """The fingerprint covers every file of the build package, of the physics, of the slaves
    and of the front end: a copy of the source tree is current for the built FMUs, and a
    change to any one of its files makes them stale."""
    copy = tmp_path / "components"
    shutil.copytree(REPO / "components", copy,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.setattr(fingerprint, "HERE", copy)
    monkeypatch.setattr(fingerprint, "NATIVE", copy / "native")
    monkeypatch.setattr(fingerprint, "BUILD", copy / "build")
    assert fingerprint.fmus_up_to_date(fmu_dir)
    files = source_tree_files(copy)
    assert set(fingerprint._source_files()) >= files
    assert {"fingerprint.py", "variables.py", "pythonfmu_binary.py", "fmi3_description.py"} <= {
        p.name for p in files if p.parent.name == "build"}
    stale = []
    for path in sorted(files):
        original = path.read_bytes()
        path.write_bytes(original + b"\n")
        if fingerprint.fmus_up_to_date(fmu_dir):
            stale.append(path.relative_to(copy).as_posix())
        path.write_bytes(original)
    assert stale == [], f"changed without making the FMUs stale: {stale}"
    assert fingerprint.fmus_up_to_date(fmu_dir)


def test_python_m_components_build_runs_the_command_line():
    """``python -m components.build`` is the package's __main__ (the command line of cli)."""
    import sys
    proc = subprocess.run([sys.executable, "-m", "components.build", "--help"],
                          capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert "--embed-python" in proc.stdout and "--fmi" in proc.stdout
