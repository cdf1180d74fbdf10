"""Tier 6: studies and tuning on Dask, with the real engine and the real FMUs (no mocks).

Every scheduler and worker a test needs is started here and stopped in every case. Runs are
short (0.5 to 1.5 s of simulated time) to keep the file at about a minute on 2 cores.
"""
from __future__ import annotations

import csv
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import numpy as np
import pytest

from orchestrator.cdpr.cli import main
from orchestrator.cdpr.results import Results
from orchestrator.cdpr.runner import run_scenario
from orchestrator.cdpr.results import error_metrics, integral_squared_winch_error
from orchestrator.cdpr.schema import load_scenario, load_study, parse_scenario
from orchestrator.cdpr.study.engine import Engine, run_study
from orchestrator.cdpr.study.plan import plan_study
from orchestrator.cdpr.study.rows import read_rows
from orchestrator.cdpr.study.tune import GainSpace, WinchLoop, minimise, synthetic_cost, tune_scenario

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "scenarios" / "paper"
CLI = [sys.executable, "-m", "orchestrator.cdpr.cli"]  # as the installed cdpr-cosim script
METRICS = ("rms_norm_mm", "rms_z_mm", "max_norm_mm")

SMALL = f"""
[study]
name = "small"
scenarios = ["{PAPER / 'elasto_static.toml'}", "{PAPER / 'rigid.toml'}"]
samples = 3
seed = 11

[simulation]
stop_time = 0.5

[[vary]]
parameter = "plant.m"
draw = "uniform"
relative = 0.10

[[vary]]
parameter = "plant.J[*]"
draw = "normal"
relative = 0.10

[[vary]]
parameter = "plant.b[1,3]"
draw = "uniform"
absolute = 5e-3
"""


def one_scenario_study(path: Path, samples: int, stop: float, seed: int = 3) -> Path:
    path.write_text(f"""
[study]
scenarios = ["{PAPER / 'elasto_static.toml'}"]
samples = {samples}
seed = {seed}
[simulation]
stop_time = {stop}
[[vary]]
parameter = "plant.m"
draw = "uniform"
relative = 0.05
""")
    return path


def rows_of(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def in_process(row: dict, stop: float, columns) -> dict:
    """The sample of a row run here, one by one, built from the row's drawn values alone:
    the scenario file with [simulation] stop_time and the values in [parameters.plant]."""
    path = PAPER / f"{row['scenario']}.toml"
    data = tomllib.loads(path.read_text())
    data["simulation"]["stop_time"] = stop
    data["parameters"] = {"plant": {c.split(".", 1)[1]: float(row[c]) for c in columns}}
    return parse_scenario(data, source=str(path), base_dir=path.parent)


@pytest.fixture(scope="module")
def engine():
    """One LocalCluster of 2 single-threaded worker processes for the module."""
    with Engine(workers=2) as e:
        yield e


@pytest.fixture(scope="module")
def small_study(tmp_path_factory, fmu_dir, engine):
    tmp = tmp_path_factory.mktemp("small")
    (tmp / "small.toml").write_text(SMALL)
    study = load_study(tmp / "small.toml")
    summary = run_study(study, tmp / "local", fmu_dir, progress=False, engine=engine)
    return tmp / "small.toml", tmp / "local", summary


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaskCluster:
    """A `dask scheduler` and two `dask worker` processes (no nanny) on 127.0.0.1."""

    def __init__(self, tmp: Path, n_workers: int = 2):
        self.address = f"tcp://127.0.0.1:{free_port()}"
        self.procs, self.workers, self.logs = [], [], []
        self.tmp, self.n_workers = tmp, n_workers

    def _start(self, args, name):
        log = open(self.tmp / f"{name}.log", "w")
        self.logs.append(log)
        p = subprocess.Popen([sys.executable, "-m", *args], stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def __enter__(self):
        try:
            port = self.address.rsplit(":", 1)[1]
            self._start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", port,
                         "--no-dashboard"], "scheduler")
            for i in range(self.n_workers):
                self.workers.append(self._start(
                    ["distributed.cli.dask_worker", self.address, "--nthreads", "1", "--no-nanny",
                     "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"], f"worker{i}"))
            from distributed import Client
            with Client(self.address, timeout="30s") as c:
                c.wait_for_workers(self.n_workers, timeout=60)
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc):
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in reversed(self.procs):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in self.logs:
            log.close()


def cli(*args, fmu_dir, **kw):
    return subprocess.run(CLI + [*map(str, args), "--fmus", str(fmu_dir)],
                          capture_output=True, text=True, cwd=REPO, **kw)


# --- the engine against runs one by one -------------------------------------------------------
def test_local_cluster_study_equals_the_samples_run_one_by_one(small_study, tmp_path, fmu_dir):
    path, out, summary = small_study
    rows = rows_of(out / "samples.csv")
    columns = ["plant.m", "plant.J[1]", "plant.J[2]", "plant.J[3]", "plant.b[1,3]"]
    assert len(rows) == 6 and {(r["sample"], r["scenario"]) for r in rows} == {
        (str(k), s) for k in range(3) for s in ("elasto_static", "rigid")}
    for row in rows:
        assert row["status"] == "completed", row["error"]
        alone = run_scenario(in_process(row, 0.5, columns), tmp_path / f"{row['scenario']}{row['sample']}",
                             fmu_dir, progress=False)
        for m in METRICS:  # bit for bit: the engine runs exactly these samples
            assert float(row[m]) == alone["metrics"][m], (row, m)
    # The draws: inside their ranges, different from sample to sample, the same for every
    # scenario (common random numbers), and independent of the number of samples.
    by_sample = {}
    for row in rows:
        values = tuple(float(row[c]) for c in columns)
        assert by_sample.setdefault(row["sample"], values) == values
        assert abs(values[0] / 20.0 - 1.0) <= 0.10 and abs(values[4] - 3.5) <= 5e-3
    assert len(set(by_sample.values())) == 3
    more = load_study(path).with_samples(5)
    tasks = plan_study(more, fmu_dir).tasks
    assert [tuple(t.values[c] for c in columns) for t in tasks if t.scenario == "rigid"][:3] \
        == [by_sample[str(k)] for k in range(3)]
    # The summary's statistics, recomputed from the rows.
    rms = sorted(float(r["rms_norm_mm"]) for r in rows if r["scenario"] == "rigid")
    s = summary["strategies"]["rigid"]
    assert (s["n_ok"], s["n_failed"]) == (3, 0)
    assert s["median_rms_mm"] == rms[1] and s["max_rms_mm"] == rms[2]
    assert s["p95_rms_mm"] == pytest.approx(rms[1] + 0.9 * (rms[2] - rms[1]), rel=1e-12)
    for name in ("summary.json", "table.md", "box_rms.png", "rms_vs_plant.m.png", "study.json"):
        assert (out / name).stat().st_size > 0


def test_keep_results_writes_each_samples_series_and_nothing_else_changes(small_study, tmp_path,
                                                                         fmu_dir, engine):
    """Without --keep-results a study writes no series (small_study); with it, each sample's
    results.csv holds the run the row reports: the metrics recomputed from the file are the
    row's, bit for bit, and samples.csv is the same as without."""
    path, local, _ = small_study
    assert not (local / "results").exists()
    out = tmp_path / "kept"
    run_study(load_study(path), out, fmu_dir, progress=False, engine=engine, keep_results=True)
    rows = rows_of(out / "samples.csv")
    files = sorted((out / "results").rglob("*.csv"))
    assert len(files) == len(rows) == 6
    for row in rows:
        series = Results.from_csv(out / "results" / row["scenario"] / f"sample-{row['sample']}.csv")
        assert len(series) == 501  # 0 to 0.5 s at 1 ms
        metrics = error_metrics(series)
        assert [repr(metrics[m]) for m in METRICS] == [row[m] for m in METRICS]
    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_time_s", "worker")}  # noqa: E731
    assert sorted(map(str, map(strip, rows))) == sorted(map(str, map(strip, rows_of(local / "samples.csv"))))


def test_study_through_a_running_scheduler_equals_the_local_cluster(small_study, tmp_path, fmu_dir):
    path, local, _ = small_study
    with DaskCluster(tmp_path) as cluster:
        proc = cli("study", path, "--out", tmp_path / "remote", "--scheduler", cluster.address,
                   "--quiet", fmu_dir=fmu_dir, timeout=180)
    assert proc.returncode == 0, proc.stderr
    expected = {(r["sample"], r["scenario"]): r for r in rows_of(local / "samples.csv")}
    got = rows_of(tmp_path / "remote" / "samples.csv")
    assert len(got) == len(expected) == 6
    workers = set()
    for row in got:
        e = expected[(row["sample"], row["scenario"])]
        assert row["status"] == "completed"
        assert [row[m] for m in METRICS] == [e[m] for m in METRICS]  # the same text: bit for bit
        workers.add(row["worker"])
    assert len(workers) == 2  # both workers took part


def test_a_worker_killed_in_the_middle_still_completes_every_sample(tmp_path, fmu_dir):
    path = one_scenario_study(tmp_path / "kill.toml", samples=8, stop=1.5)
    csv_path = tmp_path / "out" / "samples.csv"
    with DaskCluster(tmp_path) as cluster:
        proc = subprocess.Popen(CLI + ["study", str(path), "--out",
                                 str(tmp_path / "out"), "--scheduler", cluster.address, "--quiet",
                                 "--fmus", str(fmu_dir)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=REPO)
        try:
            deadline = time.monotonic() + 120
            while len(read_rows(csv_path)) < 1 and time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.05)
            done_at_kill = len(read_rows(csv_path))
            victim = cluster.workers[0]
            victim.send_signal(signal.SIGKILL)
            victim.wait(timeout=10)
            after_kill = len(read_rows(csv_path))
            out, err = proc.communicate(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert 1 <= done_at_kill < 8  # the kill came in the middle of the study
    assert proc.returncode == 0, err
    rows = rows_of(csv_path)
    assert sorted(int(r["sample"]) for r in rows) == list(range(8))  # each once, none lost
    assert all(r["status"] == "completed" for r in rows)
    survivor = f":{cluster.workers[1].pid}"
    assert all(r["worker"].endswith(survivor) for r in rows[after_kill:])  # after the kill


def test_an_interrupted_study_resumes_with_the_missing_samples_only(tmp_path, fmu_dir):
    path = one_scenario_study(tmp_path / "resume.toml", samples=8, stop=1.5)
    out = tmp_path / "out"
    csv_path = out / "samples.csv"
    proc = subprocess.Popen(CLI + ["study", str(path), "--out", str(out),
                             "--workers", "2", "--quiet", "--fmus", str(fmu_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        deadline = time.monotonic() + 120
        while len(read_rows(csv_path)) < 1 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        # SIGTERM, which the command turns into an interrupt as it does Ctrl-C: a test run from
        # a background job may have SIGINT ignored, and the child would inherit that.
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    first = csv_path.read_text()
    n_first = len(rows_of(csv_path))
    assert proc.returncode != 0 and "run the same command again" in err, err
    assert 1 <= n_first < 8
    assert not Path(out / "summary.json").read_text().count('"complete": true')
    again = cli("study", path, "--out", out, "--workers", "2", "--quiet", fmu_dir=fmu_dir, timeout=180)
    assert again.returncode == 0, again.stderr
    text = csv_path.read_text()
    assert text.startswith(first)  # what ran first is kept as it was
    rows = rows_of(csv_path)
    assert sorted(int(r["sample"]) for r in rows) == list(range(8))  # only the missing ones ran
    assert len(rows) - n_first == 8 - n_first
    # A third run has nothing to do; another study in the same folder is refused.
    third = cli("study", path, "--out", out, "--quiet", fmu_dir=fmu_dir, timeout=60)
    assert third.returncode == 0 and csv_path.read_text() == text
    other = one_scenario_study(tmp_path / "other.toml", samples=8, stop=1.5, seed=4)
    refused = cli("study", other, "--out", out, "--quiet", fmu_dir=fmu_dir, timeout=60)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    assert "belongs to another study" in refused.stderr and "seed" in refused.stderr


# --- bad input and failing samples ------------------------------------------------------------
@pytest.mark.parametrize("text, where", [
    ('[study]\nscenarios = ["S"]\ncolour = 1\n', "[study]: unknown key 'colour'"),
    ('[study]\nscenarios = ["S"]\n[[vary]]\nparameter = "plant.m"\ndraw = "beta"\nrelative = 0.1\n',
     "[[vary]] 1 draw: 'beta' is not allowed; allowed values: uniform, normal, grid"),
    ('[study]\nscenarios = ["S"]\n[[vary]]\nparameter = "plant.m"\ndraw = "uniform"\nrelative = 1.5\n',
     "[[vary]] 1 relative: 1.5 is not allowed"),
    ('[study]\nscenarios = ["S"]\n[[vary]]\nparameter = "plant.m"\ndraw = "uniform"\n',
     "[[vary]] 1: a uniform draw needs exactly one of 'relative'"),
    ('[study]\nscenarios = ["S"]\n[[vary]]\nparameter = "engine.m"\ndraw = "grid"\nvalues = [1.0]\n',
     "[[vary]] 1 parameter: 'engine.m' must be"),
    ('[study]\nscenarios = ["missing.toml"]\n', "[study] scenarios: 'missing.toml' is not a file"),
    ('[study]\nscenarios = ["S"]\n[simulation]\nstop = 2.0\n', "[simulation]: unknown key 'stop'"),
    ('[study]\nscenarios = ["S"]\nsamples = 3\n[[vary]]\nparameter = "plant.m"\ndraw = "grid"\n'
     'values = [10.0, 20.0]\n', "[study] samples: 3: the study draws nothing at random"),
    ('[study]\nscenarios = ["S"]\n[[vary]]\nparameter = "plant.J[4]"\ndraw = "uniform"\n'
     'relative = 0.1\n', "[[vary]] 1 parameter: FMU instance 'plant' (CdprPlant.fmu) has no "
     "variable 'J[4]'; it has J[1], J[2], J[3]"),
    ('[study]\nscenarios = ["S"]\n[[vary]]\nparameter = "pid.Kp[1]"\ndraw = "grid"\n'
     'values = [1.0]\n', "is set by [controller] kp, ki, kd"),
])
def test_a_bad_study_file_is_one_line_naming_the_file_and_key(tmp_path, fmu_dir, capsys, text, where):
    path = tmp_path / "bad.toml"
    path.write_text(text.replace('"S"', f'"{PAPER / "rigid.toml"}"'))
    rc = main(["study", str(path), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"error: {path}: ") and where in err, err
    assert not (tmp_path / "out" / "samples.csv").exists()


def test_a_study_file_with_four_mistakes_gets_four_lines(tmp_path, fmu_dir, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(f"""
[study]
scenarios = ["{PAPER / 'rigid.toml'}"]
seed = -1
colour = 1
[simulation]
stop_time = "late"
[[vary]]
parameter = "plant.m"
draw = "beta"
relative = 0.1
""")
    rc = main(["study", str(path), "--out", str(tmp_path / "out"), "--fmus", str(fmu_dir), "--quiet"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and all(line.startswith(f"error: {path}: ") for line in lines), lines
    expected = ["[study]: unknown key 'colour'", "[study] seed: -1 is not allowed; it must be >= 0",
                "[simulation] stop_time: expected a number, got str 'late'",
                "[[vary]] 1 draw: 'beta' is not allowed; allowed values: uniform, normal, grid"]
    assert len(lines) == len(expected) and all(any(e in line for line in lines) for e in expected), lines


def test_a_failing_sample_is_a_failed_row_and_the_others_finish(tmp_path, fmu_dir, engine):
    """A plant of 1e5 kg: its cables cannot hold it and the plant finds no static equilibrium."""
    path = tmp_path / "heavy.toml"
    path.write_text(f"""
[study]
scenarios = ["{PAPER / 'elasto_static.toml'}", "{PAPER / 'rigid.toml'}"]
[simulation]
stop_time = 0.5
[[vary]]
parameter = "plant.m"
draw = "grid"
values = [20.0, 1e5, 22.0]
""")
    summary = run_study(load_study(path), tmp_path / "out", fmu_dir, progress=False, engine=engine)
    rows = {(r["sample"], r["scenario"]): r for r in rows_of(tmp_path / "out" / "samples.csv")}
    assert len(rows) == 6
    for scen in ("elasto_static", "rigid"):
        heavy = rows[("1", scen)]
        assert heavy["status"] == "failed" and heavy["rms_norm_mm"] == ""
        assert "no static equilibrium" in heavy["error"] and "plant" in heavy["error"]
        for k in ("0", "2"):
            assert rows[(k, scen)]["status"] == "completed" and float(rows[(k, scen)]["rms_norm_mm"]) > 0
        assert (summary["strategies"][scen]["n_ok"], summary["strategies"][scen]["n_failed"]) == (2, 1)
    # The nominal sample (m = 20 kg, the file's value) equals the scenario run as it is.
    alone = run_scenario(parse_scenario({**tomllib.loads((PAPER / "rigid.toml").read_text()),
                                         "simulation": {"stop_time": 0.5}}, source="<rigid>"),
                         tmp_path / "alone", fmu_dir, progress=False)
    assert float(rows[("0", "rigid")]["rms_norm_mm"]) == alone["metrics"]["rms_norm_mm"]


# --- tuning ------------------------------------------------------------------------------------
def test_the_gain_space_keeps_every_point_inside_the_stated_bounds():
    loop = WinchLoop(inertia=1e-3, friction=1e-3, reflected=1e-3 + 20.0 * 0.05 ** 2, step=1e-3)
    rng = np.random.default_rng(0)
    for u in rng.random((2000, 3)):
        kp, ki, kd = loop.gains(u)
        zeta = (1e-3 + kd) / (2.0 * math.sqrt(kp * loop.reflected))
        assert 0.05 <= kp <= 20.0 * (1 + 1e-12)
        assert kd * 1e-3 / 1e-3 <= 1.5 * (1 + 1e-12) and kd >= 0.01
        assert zeta >= 0.4 * (1 - 1e-9) or kd == 0.01
        assert 0.0 <= ki <= min(5.0, 0.5 * (1e-3 + kd) * kp / loop.reflected) * (1 + 1e-12)
        assert np.allclose(loop.gains(loop.point(kp, ki, kd)), (kp, ki, kd), rtol=1e-9)
    for model, (kp, ki, kd) in {"rigid": (3.0, 1.5, 1.5), "elasto_static": (0.53, 0.2, 0.18),
                                "elasto_dynamic": (0.33, 0.16, 0.15)}.items():
        assert loop.point(kp, ki, kd) is not None, model  # the paper's gains lie inside


@pytest.mark.parametrize("per_winch", [False, True])
def test_tune_recovers_the_known_minimum_of_a_synthetic_cost_through_the_engine(engine, per_winch):
    loop = WinchLoop(inertia=1e-3, friction=1e-3, reflected=0.051, step=1e-3)
    space = GainSpace([loop] * 3, per_winch)
    target = space.gains([0.62, 0.35, 0.4] * (3 if per_winch else 1))

    def evaluate(points):
        futures = [engine.submit(synthetic_cost, space.gains(x), target) for x in points]
        return engine.client.gather(futures)

    budget = 300 if per_winch else 60
    x, cost, history = minimise(evaluate, space.dim, budget, batch=4, seed=5)
    assert len(history) == budget
    found = space.gains(x)
    for key in ("kp", "ki", "kd"):
        assert np.allclose(found[key], target[key], rtol=0.05), (key, found[key], target[key])
    assert cost == min(h["cost"] for h in history) < 1e-2


def test_tune_on_a_short_run_is_no_worse_than_the_scenarios_gains(tmp_path, fmu_dir, engine):
    scen = load_scenario(PAPER / "elasto_static.toml")
    result = tune_scenario(scen, tmp_path / "tune", fmu_dir, budget=8, cost="ise", stop_time=0.5,
                           progress=False, engine=engine)
    assert (tmp_path / "tune" / "tuned.json").is_file() and result["complete"]
    assert len(result["evaluations"]) == 8 and result["own_gains_inside_bounds"]
    assert result["cost"] <= result["own_cost"]
    # Both costs again, here, in-process, from the recorded columns: bit for bit.
    for gains, expected in ((result["gains"], result["cost"]), (result["own_gains"], result["own_cost"])):
        data = tomllib.loads((PAPER / "elasto_static.toml").read_text())
        data["controller"].update(gains)
        data["simulation"]["stop_time"] = 0.5
        run = run_scenario(parse_scenario(data, source="<tuned>"), tmp_path / "check", fmu_dir,
                           progress=False)
        res = Results.from_csv(run["results_csv"])
        e = res.vector("reference", "q_ref") - res.vector("plant", "q")
        ise = float(sum(0.5 * (a + b) * dt for a, b, dt in zip(
            np.sum(e[1:] ** 2, axis=1), np.sum(e[:-1] ** 2, axis=1), np.diff(res.time))))
        assert integral_squared_winch_error(res) == pytest.approx(ise, rel=1e-12)
        assert integral_squared_winch_error(res) == expected


def test_study_and_tune_commands_have_help():
    for command in ("study", "tune"):
        proc = subprocess.run(CLI + [command, "--help"], capture_output=True,
                              text=True)
        assert proc.returncode == 0 and "--scheduler" in proc.stdout and "--workers" in proc.stdout


def test_paper_robot_studies_unchanged(fmu_dir):
    """The shipped robustness study on the paper robot plans as before the expansion of
    ``[*]`` moved to the plan (digests from the code of commit febb6a1): its definition, its
    columns (J[1] .. J[3], b[1,1] .. b[3,3]) and its drawn values."""
    from orchestrator.cdpr.study.samples import canonical_digest
    plan = plan_study(load_study(REPO / "scenarios" / "studies" / "robustness.toml")
                      .with_samples(3), fmu_dir)
    names = ["m", "E"] + [f"{p}[{i}]" for p in ("J", "f_v", "r") for i in (1, 2, 3)] \
        + [f"b[{i},{j}]" for i in (1, 2, 3) for j in (1, 2, 3)]
    assert plan.columns[2:2 + len(names)] == [f"plant.{n}" for n in names]
    assert plan.parts["study"] == "0b9fbefdad07d4ed1399515c4683de8c14e20a65bb91930e6391d0885a998c93"
    assert canonical_digest([t.values for t in plan.tasks]) \
        == "f968f42b3057792c190e8971e2aa6273233f3dba9f58328389d958018897047c"
