"""The robot the FMUs are built for: what ``cdpr-cosim build --robot FILE`` writes here.

The FMUs' per-cable variables have one element per cable of this robot, and its data are their
start values. This file is the paper's robot (``robots/paper.toml``), as the build writes it
from that file (a test checks that the two agree); a build for another robot writes its own
copy into the FMU's package, never into the source tree. SI units: m, kg, m/s2, Pa, N.s/m,
m/rad, kg.m2, N.m.s/rad, N, N.m. Standard library only (it runs inside the FMUs).
"""

inf = float("inf")

ROBOT = {
    "name": "paper",
    "source": ("Baklouti, Caro, Courteille, Elasto-Dynamic Model-Based Control of Non-Redundant "
               "Cable-Driven Parallel Robots, ROMANSY 22 (2018), section 3; winch data: "
               "docs/model.md, Actuator data"),
    "exit_points": ((2.0, -2.0, 3.5), (-2.0, -2.0, 3.5), (0.0, 2.0, 3.5)),
    "mass": 20.0,
    "gravity": 9.81,
    "E": 70000000000.0,
    "diameter": 0.001,
    "damping": 0.0,
    "drum_radius": (0.05, 0.05, 0.05),
    "winch_inertia": (0.001, 0.001, 0.001),
    "viscous_friction": (0.001, 0.001, 0.001),
    "torque_limit": (inf, inf, inf),
    "t_min": (0.0, 0.0, 0.0),
    "t_max": (inf, inf, inf),
}

#: Number of cables N.
N_CABLES = len(ROBOT["exit_points"])
