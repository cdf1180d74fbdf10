"""The calibration experiment on the scenario's plant FMU, through the core master.

For each pose the plant FMU and the PID FMU run alone (no reference FMU): the PID holds the
winches at the nominal model's angles for the pose with the nominal holding torques as its
feed-forward, and PD gains of its own (no integral, so the rest is reached without a slow
integral and recorded as it is). The plant is homed on the reference FMU's cable lengths
l0, as in a run of the scenario. After ``hold_time`` the winch angles, the commanded torques
and the EE position are read; an external instrument adds its noise to the position, the
motor's to the torques.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from components.physics.params import RobotParams, cable_stiffness_product

from ...core.algorithms import ALGORITHMS
from ...core.execution import Execution
from ...core.observers import TimeSeriesObserver
from ...core.system import System
from ..roles import cable_count, connections_among
from ..runner import prepare, variables_of
from ..schema import CalibrationSettings, Scenario
from .identify import Noise
from .model import Measurement, PoseCommand

#: The hold: the PID and the plant, wired as in the CDPR system without the reference FMU.
HOLD_ORDER = ("pid", "plant")
HOLD_CONNECTIONS = connections_among(HOLD_ORDER)
_VECTORS = {"plant": ("q", "qd", "x", "v", "tau"), "pid": ("zeta_m",)}
RECORDED = tuple((inst, f"{name}[{i}]") for inst, names in _VECTORS.items() for name in names
                 for i in (1, 2, 3))


class ExperimentSetup(NamedTuple):
    """What the experiment takes from the scenario."""

    fmus: dict  # role -> FMU path
    step_size: float  # s
    plant_values: dict  # the scenario's plant parameters, by FMI name
    home_l0: tuple  # the reference FMU's l0, on which the plant is homed [m]
    nominal: RobotParams  # the reference FMU's robot model, homed on home_l0
    d_cable: float  # the reference FMU's cable diameter [m]
    plant: RobotParams  # the plant's data (the truth, if the plant is our CdprPlant)


class Hold(NamedTuple):
    """One pose as held (noise-free) and whether it came to rest."""

    measurement: Measurement
    tau: tuple  # plant cable tensions [N]
    speed: float  # |mean EE velocity| over the averaging time [m/s]
    error: str | None  # why the hold failed, or None


def real_values(variables: dict, values: dict) -> dict:
    """An FMU's Real values: its model description's start values updated with ``values``."""
    out = {n: float(var.start) for n, var in variables.items()
           if var.type == "Real" and var.start is not None}
    out.update(values)
    return out


def robot_values(v: dict, l0) -> RobotParams:
    """RobotParams from an FMU's values by FMI name (:func:`real_values`)."""
    vec = lambda name: [v[f"{name}[{i}]"] for i in (1, 2, 3)]  # noqa: E731
    return RobotParams(b=[[v[f"b[{i},{j}]"] for j in (1, 2, 3)] for i in (1, 2, 3)],
                       mass=v["m"], gravity=v["g"], es=cable_stiffness_product(v["E"], v["d_cable"]),
                       r=vec("r"), inertia=vec("J"), friction=vec("f_v"), damping=v["c_damp"],
                       l0=l0, q0=vec("q0"))


def experiment_setup(scenario: Scenario, fmu_dir) -> ExperimentSetup:
    """Resolve the scenario (every check of a run) and read the homing lengths from its
    initialization.

    Raises
    ------
    CosimError
        If the scenario cannot be run (FMUs, parameters, interfaces).
    """
    execution = prepare(scenario, fmu_dir, progress=False)
    variables = variables_of(execution.system.fmus)
    cables = cable_count(variables)
    if cables != 3:  # the identification's unknowns and the holds are those of three cables
        from .model import CalibrationDesignError
        raise CalibrationDesignError(
            f"{scenario.source}: [robot] file: the robot has {cables} cables; calibrate "
            "identifies robots of 3 cables only so far")
    initial = execution.initial_values()
    home = tuple(initial[f"plant.l0[{i}]"] for i in (1, 2, 3))
    params = execution.parameters
    reference = real_values(variables["reference"], params["reference"])
    return ExperimentSetup(
        fmus={r: execution.system.fmus[r] for r in HOLD_ORDER},
        step_size=scenario.simulation.step_size, plant_values=dict(params["plant"]), home_l0=home,
        nominal=robot_values(reference, home), d_cable=reference["d_cable"],
        plant=robot_values(real_values(variables["plant"], params["plant"]), home))


def _hold_parameters(setup: ExperimentSetup, command: PoseCommand, s: CalibrationSettings) -> dict:
    pid, plant = {}, dict(setup.plant_values)
    for i in (1, 2, 3):
        pid.update({f"q_ref[{i}]": command.q_ref[i - 1], f"qd_ref[{i}]": 0.0,
                    f"zeta_ff[{i}]": command.zeta_ff[i - 1], f"Kp[{i}]": s.hold_kp,
                    f"Ki[{i}]": 0.0, f"Kd[{i}]": s.hold_kd})
        plant.update({f"l0[{i}]": setup.home_l0[i - 1], f"q_init[{i}]": command.q_ref[i - 1]})
    return {"pid": pid, "plant": plant}


def hold_pose(setup: ExperimentSetup, command: PoseCommand, s: CalibrationSettings) -> Hold:
    """Hold one pose for ``s.hold_time``; the readings are the means over its last
    ``s.average_time``, the speed that of the EE's mean velocity over that time (its drift:
    with noisy encoders the hold jitters about the pose)."""
    system = System(fmus=setup.fmus, connections=HOLD_CONNECTIONS, order=HOLD_ORDER)
    recorder = TimeSeriesObserver(RECORDED)
    outcome = Execution(system, ALGORITHMS["gauss-seidel"](), 0.0, s.hold_time, setup.step_size,
                        _hold_parameters(setup, command, s), [recorder]).run()
    series = recorder.series()
    n = max(1, int(round(s.average_time / setup.step_size)))
    tail = {name: np.asarray(col[-n:], dtype=float) for name, col in series.items()}
    mean = lambda inst, name: tuple(float(np.mean(tail[f"{inst}.{name}[{i}]"]))  # noqa: E731
                                    if len(tail["time"]) else float("nan") for i in (1, 2, 3))
    speed = float(np.linalg.norm(mean("plant", "v")))  # the drift; noise averages out
    error = None if outcome.status == "completed" else outcome.error["message"]
    return Hold(Measurement(mean("plant", "q"), mean("pid", "zeta_m"), mean("plant", "x")),
                mean("plant", "tau"), speed, error)


def hold_problems(holds, s: CalibrationSettings) -> list[str]:
    """Every pose that failed, did not come to rest, or has a cable below ``min_tension``."""
    out = []
    for k, h in enumerate(holds, start=1):
        if h.error is not None:
            out.append(f"pose {k}: the hold failed: {h.error}")
        elif not h.speed < s.still_speed:
            out.append(f"pose {k}: not still after hold_time = {s.hold_time:g} s (speed "
                       f"{h.speed:.3g} m/s >= still_speed = {s.still_speed:g} m/s); hold longer")
        slack = [i + 1 for i, t in enumerate(h.tau) if not t >= s.min_tension]
        if h.error is None and slack:
            out.append(f"pose {k}: cable(s) {slack} at tension {[round(t, 3) for t in h.tau]} N, "
                       f"below min_tension = {s.min_tension:g} N (slack)")
    return out


def with_noise(measurements, noise: Noise, rng: np.random.Generator) -> list[Measurement]:
    """The measurements as the instrument (x) and the motors (zeta) report them."""
    out = []
    for m in measurements:
        x = np.asarray(m.x) + rng.normal(0.0, noise.x, 3)
        zeta = np.asarray(m.zeta) + rng.normal(0.0, noise.zeta, 3)
        out.append(Measurement(m.q, tuple(zeta.tolist()), tuple(x.tolist())))
    return out
