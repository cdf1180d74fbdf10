"""What a user notices first: the version, the units on the figures' axes, the run's record of
its FMUs, progress on long commands, and messages said once."""
from __future__ import annotations

import hashlib
import io
import json
import logging
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest

from orchestrator.cdpr.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_version_is_the_one_pyproject_declares(capsys):
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"cdpr-cosim {declared}"


def _declared_units(fmu: Path) -> dict:
    """Variable name -> unit attribute, read from the model description's XML itself."""
    with zipfile.ZipFile(fmu) as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    return {sv.get("name"): (sv.find("Real").get("unit") if sv.find("Real") is not None else None)
            for sv in root.iter("ScalarVariable")}


def test_a_studys_figure_axes_carry_the_unit_the_fmu_declares(fmu_dir, tmp_path, monkeypatch):
    """The plan's unit of each varied parameter is the unit attribute of that variable in the
    FMU's modelDescription.xml (a [controller] gain: the PID's Kp[1]), and the figure's x axis
    is labelled with it, not with "(SI units)"."""
    from matplotlib.axes import Axes

    from orchestrator.cdpr.schema import load_study
    from orchestrator.cdpr.study.plan import plan_study
    from orchestrator.cdpr.study.report import plot_against

    study_file = tmp_path / "units.toml"
    study_file.write_text(f"""
[study]
scenarios = ["{REPO / 'scenarios/paper/elasto_static.toml'}"]
samples = 2
[[vary]]
parameter = "plant.m"
draw = "uniform"
relative = 0.05
[[vary]]
parameter = "plant.J[*]"
draw = "uniform"
relative = 0.05
[[vary]]
parameter = "controller.kp"
draw = "grid"
values = [100.0, 120.0]
""")
    plan = plan_study(load_study(study_file), fmu_dir)
    plant, pid = _declared_units(fmu_dir / "CdprPlant.fmu"), _declared_units(fmu_dir / "CdprPid.fmu")
    assert plan.units == {"plant.m": plant["m"], "plant.J[1]": plant["J[1]"],
                          "plant.J[2]": plant["J[2]"], "plant.J[3]": plant["J[3]"],
                          "controller.kp": pid["Kp[1]"]}
    assert plant["m"] == "kg"

    labels = []
    monkeypatch.setattr(Axes, "set_xlabel", lambda self, text, *a, **k: labels.append(text))
    plot_against("plant.m", {"s": ([20.0], [1.0])}, tmp_path / "a.png", plan.units["plant.m"])
    plot_against("plant.x", {"s": ([20.0], [1.0])}, tmp_path / "b.png", "")
    assert labels == ["plant.m [kg]", "plant.x (no unit declared)"]


@pytest.mark.parametrize("value, text", [(0.0, "zeta_max[2] = 0.0"), (-3.0, "zeta_max[2] = -3.0"),
                                         (float("nan"), "zeta_max[2] = nan")])
def test_a_bad_torque_limit_is_said_once(value, text):
    """zeta_max out of range (its declared minimum, or NaN, which no bound catches) is one
    message about zeta_max[2], not one from the bounds and another from the physics."""
    from components.cdpr_pid import CdprPid

    pid = CdprPid(instance_name="pid")
    pid.setup_experiment(0.0)
    by_name = {v.name: v.value_reference for v in pid.vars.values()}
    pid.set_boolean([by_name["limit_torque"]], [True])
    pid.set_real([by_name["zeta_max[2]"]], [value])
    pid.exit_initialization_mode()
    said = " | ".join(m.msg for m in pid.log_queue)
    assert said.count("zeta_max[2]") == 1, said
    assert text in said and "zeta_max[1]" not in said


def short_scenario(tmp_path: Path, stop_time: float = 0.05) -> Path:
    """The paper's elasto-static scenario, cut to ``stop_time`` seconds."""
    text = (REPO / "scenarios/paper/elasto_static.toml").read_text()
    path = tmp_path / "short.toml"
    path.write_text(text.replace("stop_time = 15.0", f"stop_time = {stop_time}"))
    return path


def test_a_runs_summary_names_each_fmu_by_absolute_path_and_sha256(fmu_dir, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(short_scenario(tmp_path)), "--out", str(out), "--fmus",
                 str(fmu_dir), "--quiet"]) == 0
    fmus = json.loads((out / "summary.json").read_text())["fmus"]
    assert set(fmus) == {"reference", "pid", "plant"}
    for inst, record in fmus.items():
        path = Path(record["path"])
        assert path.is_absolute() and path.parent == fmu_dir.resolve()
        assert record["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


# --- progress on the long commands ------------------------------------------------------------
class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_task_progress_is_a_bar_on_a_terminal_and_lines_elsewhere():
    from orchestrator.core.progress import TaskProgress

    plain, terminal = io.StringIO(), _Terminal()
    for stream in (plain, terminal):
        with TaskProgress(2, "demo", "task", stream=stream) as progress:
            progress.note("starting")
            progress.advance("first")
            progress.advance("second")
    assert plain.getvalue().splitlines() == ["demo: starting", "demo: 1/2 tasks done (first)",
                                             "demo: 2/2 tasks done (second)"]
    bar = terminal.getvalue()
    assert "\rdemo: " in bar and "/2 [" in bar and "tasks done" not in bar
    quiet = io.StringIO()
    with TaskProgress(1, "demo", "task", enabled=False, stream=quiet) as progress:
        progress.advance("x")
    assert quiet.getvalue() == ""


def test_calibrate_says_each_pose_held(fmu_dir):
    """The experiment's progress reaches the display pose by pose, even when the calibration
    then fails (a heavier plant is not still after 0.2 s holds)."""
    from orchestrator.cdpr.calibration import calibrate
    from orchestrator.cdpr.calibration.model import CalibrationError
    from orchestrator.cdpr.schema import CalibrationSettings, parse_scenario
    from orchestrator.core.progress import TaskProgress

    stream = io.StringIO()
    heavy = parse_scenario({"parameters": {"plant": {"m": 22.0}}})
    with pytest.raises(CalibrationError):
        with TaskProgress(0, "calibrate", "pose", stream=stream) as progress:
            calibrate(heavy, CalibrationSettings(hold_time=0.2), fmu_dir, progress=progress)
    lines = stream.getvalue().splitlines()
    assert lines == [f"calibrate: {k}/12 poses done (pose {k} held)" for k in range(1, 13)]


def test_check_exercise_says_each_check_done(fmu_dir, capsys):
    from orchestrator.compliance.exercise import NAMES
    fmu = str(fmu_dir / "CdprPid.fmu")
    assert main(["check", "--exercise", "--checks", "life-cycle,state", fmu]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == ["check --exercise: 1/2 checks done (CdprPid.fmu exercise.life-cycle pass)",
                   "check --exercise: 2/2 checks done (CdprPid.fmu exercise.state pass)"]
    assert {"life-cycle", "state"} <= set(NAMES)
    assert main(["check", "--exercise", "--quiet", "--checks", "state", fmu]) == 0
    assert capsys.readouterr().err == ""


# --- a study's FMU messages ---------------------------------------------------------------------
SLACK_STUDY = """
[study]
scenarios = ["{scenario}"]
[simulation]
stop_time = 0.3
[[vary]]
parameter = "plant.b[1,3]"
draw = "grid"
values = [0.3]
"""


def test_a_samples_fmu_messages_are_tagged_or_kept_quiet(fmu_dir, tmp_path, capfd):
    """Exit point 1 lowered to 0.3 m: cable 1 goes slack and the plant warns. The warning is
    printed tagged with the scenario and sample when FMU messages are wanted, and nothing at
    all is printed otherwise (no bare message through Python's last-resort handler)."""
    from orchestrator.cdpr.schema import load_study
    from orchestrator.cdpr.study.engine import run_sample
    from orchestrator.cdpr.study.plan import plan_study

    path = tmp_path / "slack.toml"
    path.write_text(SLACK_STUDY.format(scenario=REPO / "scenarios/paper/rigid.toml"))
    plan = plan_study(load_study(path), fmu_dir)
    [task] = plan.tasks
    blobs = {d: Path(p).read_bytes() for d, p in plan.files.items()}
    capfd.readouterr()
    assert run_sample(task, blobs, fmu_messages=False).status == "completed"
    assert capfd.readouterr().err == ""
    assert run_sample(task, blobs, fmu_messages=True).status == "completed"
    err = capfd.readouterr().err.splitlines()
    assert err and all(line.startswith("rigid sample 0: ") for line in err), err
    assert any("cable 1 is slack" in line for line in err)



def test_tagged_fmu_messages_of_samples_overlapping_in_threads_carry_their_own_tag(
        capsys, monkeypatch):
    """A worker with several threads (a user's --scheduler cluster) runs samples at once: each
    line carries the tag of the sample of its own thread, and a thread that runs no sample
    still has its messages handled by the handlers above (here pytest's), never tagged."""
    import threading

    from orchestrator.cdpr.study.engine import _TaggedFmuMessages

    fmu_log = logging.getLogger("orchestrator.fmu")
    # A worker's logger as a fresh process has it: no level of its own (the command line of an
    # in-process test before this one may have set CRITICAL, its "quiet").
    monkeypatch.setattr(fmu_log, "level", logging.NOTSET)
    both_in = threading.Barrier(2)
    one_done = threading.Event()

    def sample(tag, first):
        with _TaggedFmuMessages.sample(tag, True):
            both_in.wait()  # both samples run now
            fmu_log.warning("%s: from %s", "inst", tag)
            if first:
                one_done.set()  # leaves its sample while the other still runs
            else:
                one_done.wait()
            fmu_log.warning("%s: again from %s", "inst", tag)

    threads = [threading.Thread(target=sample, args=(tag, tag == "A sample 0"))
               for tag in ("A sample 0", "B sample 1")]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    lines = capsys.readouterr().err.splitlines()
    assert sorted(lines) == sorted(f"{tag}: inst: {what} {tag}" for what in ("from", "again from")
                                   for tag in ("A sample 0", "B sample 1")), lines
    above = []  # a handler above, as a user's logging configuration has

    class Above(logging.Handler):
        def emit(self, record):
            above.append(record.getMessage())

    handler = Above(logging.WARNING)
    logging.getLogger("orchestrator").addHandler(handler)
    try:
        fmu_log.warning("no sample here")
    finally:
        logging.getLogger("orchestrator").removeHandler(handler)
    assert above == ["no sample here"]
    assert capsys.readouterr().err == ""


# --- docs that match ------------------------------------------------------------------------------
def test_fmus_readme_lists_every_fmu_the_build_makes():
    from components.build import FMUS
    text = (REPO / "fmus/README.md").read_text()
    assert [name for name in FMUS if f"`{name}.fmu`" not in text] == []


def test_the_export_warning_points_at_the_page_that_explains_it(fmu_dir, tmp_path, capsys):
    import re
    assert main(["export", str(REPO / "scenarios/paper/elasto_static.toml"), "--out",
                 str(tmp_path / "x"), "--fmus", str(fmu_dir)]) == 0
    warning = capsys.readouterr().err
    page, section = re.search(r"see (docs/[\w-]+\.md), '([^']+)'", warning).groups()
    text = (REPO / page).read_text()
    assert f"## {section}\n" in text
    body = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    assert "one-step delay" in body and "Jacobi" in body


def test_command_line_page_shows_every_option_of_every_subcommand():
    """Each option the parser defines for a subcommand appears in docs/command-line.md's
    synopsis line(s) of that subcommand."""
    from orchestrator.cdpr.cli import build_parser
    text = (REPO / "docs/command-line.md").read_text()
    synopsis = text.split("```", 2)[1]
    blocks, current = {}, None
    for line in synopsis.splitlines():
        if line.startswith("cdpr-cosim "):
            current = line.split()[1]
            blocks[current] = blocks.get(current, "") + line
        elif current and line.startswith(" ") and not line.strip().startswith("#"):
            blocks[current] += line
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    everywhere = set(parser._option_string_actions)  # global options, taken after a subcommand too
    missing = []
    for name, p in sub.choices.items():
        for action in p._actions:
            for opt in action.option_strings:
                if opt.startswith("--") and opt not in everywhere and opt not in blocks.get(name, ""):
                    missing.append(f"{name} {opt}")
    assert missing == []
    for opt in ("--version", "--traceback", "--verbose"):
        assert opt in text
