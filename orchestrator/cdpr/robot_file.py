"""Robot description files: a cable robot's data in one TOML file, SI units throughout.

Every problem of a file is reported at once, one line each (``file: [table] key: what is wrong;
what is allowed``), as for scenario files. The format (every key but the cables' exit points
has a default; unknown tables and keys are errors)::

    name = "paper"                    # default: the file name
    source = "where the data come from"
    model = "point"                   # point (a point-mass platform) | rigid (a rigid body)
    gravity = 9.81                    # m/s^2, along -z

    [platform]
    mass = 20.0                       # kg
    # model = "rigid" only:
    # centre_of_mass = [0, 0, 0]      # m, in platform axes
    # inertia = [[...], [...], [...]] # kg.m2, about the centre of mass, in platform axes

    [cable_defaults]                  # what every [[cable]] has unless it says otherwise
    t_min = 0.0                       # N, lowest tension the tension distribution may use
    t_max = inf                       # N, highest (inf: no bound)
    E = 70e9                          # Pa, the cable's modulus ...
    diameter = 1e-3                   # m, ... and diameter; or instead of both:
    # EA = 54977.87                   # N, the axial rigidity
    damping = 0.0                     # N.s/m, Kelvin-Voigt
    law = "paper"                     # the cable law: paper (tau = EA (L - l_u) / L, eq. 5)
    drum_radius = 0.05                # m/rad, cable length per winch radian
    winch_inertia = 1e-3              # kg.m2
    viscous_friction = 1e-3           # N.m.s/rad
    torque_limit = inf                # N.m (inf: none)

    [[cable]]                         # one table per cable, in the order of the winches
    name = "1"                        # default: its number
    exit_point = [2.0, -2.0, 3.5]     # m, where the cable leaves the frame
    # attachment = [0, 0, 0]          # m, on the platform, in platform axes (rigid only)
    # any key of [cable_defaults] overrides the default for this cable

    [poses]                           # named poses [m] (rigid: [x, y, z, roll, pitch, yaw])
    start = [1.0, -1.0, 0.25]

The defaults are the paper robot's (``components/physics/params.py``): a file that gives only
the exit points describes the paper's cables, winches and payload.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, NamedTuple

from components.physics import params

from .file_checks import BadValue, Problems, ScenarioError, Table, number, one_of, read_toml, text


class RobotFileError(ScenarioError):
    """A robot description file is malformed; each problem names the file, the key and what is
    allowed."""


#: Models of the platform: what each needs beyond the cables.
MODELS = ("point", "rigid")
#: Cable laws: name -> what it is (the first is the default).
CABLE_LAWS = {"paper": "tau = EA (L - l_u) / L (the paper's eq. 5)"}
#: Fewest cables a platform of each model needs to be held in every direction.
MIN_CABLES = {"point": 3, "rigid": 6}


def _finite_or_inf(value) -> float:
    """A number that may be +inf (a bound that does not bind), never NaN or -inf."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise BadValue(f"expected a number, got {type(value).__name__} {value!r}")
    if math.isnan(value) or value == -math.inf:
        raise BadValue(f"{value!r} is not a number this key takes; it must be finite or inf")
    return float(value)


def _at_least(check, low: float, unit: str, strict: bool):
    def checked(value):
        out = check(value)
        if (out <= low) if strict else (out < low):
            raise BadValue(f"{value!r} {unit} is out of range; it must be {'>' if strict else '>='} "
                           f"{low:g} {unit}")
        return out
    return checked


def point3(value) -> tuple:
    """Three finite numbers [m]."""
    if not isinstance(value, list) or len(value) != 3:
        raise BadValue(f"expected a list of 3 numbers [m], got {value!r}")
    return tuple(number(v) for v in value)


def matrix3(value) -> tuple:
    """A 3 x 3 matrix of finite numbers, as three rows."""
    if not isinstance(value, list) or len(value) != 3 or not all(
            isinstance(row, list) and len(row) == 3 for row in value):
        raise BadValue(f"expected 3 rows of 3 numbers, got {value!r}")
    return tuple(tuple(number(v) for v in row) for row in value)


def positive_definite(m) -> bool:
    """Whether the symmetric 3 x 3 matrix ``m`` is positive definite (Sylvester's criterion)."""
    d1 = m[0][0]
    d2 = m[0][0] * m[1][1] - m[0][1] * m[1][0]
    d3 = (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
          - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
          + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
    return d1 > 0 and d2 > 0 and d3 > 0


@dataclass(frozen=True)
class CableData:
    """One cable and its winch, in SI units (see the module docstring for each key)."""

    name: str
    exit_point: tuple
    attachment: tuple | None
    t_min: float
    t_max: float
    ea: float
    damping: float
    law: str
    drum_radius: float
    winch_inertia: float
    viscous_friction: float
    torque_limit: float
    #: The modulus [Pa] and diameter [m] the cable's EA comes from (the file's, else the
    #: defaults), and whether the file gave EA itself instead.
    young_modulus: float = params.DEFAULT_YOUNG_MODULUS
    diameter: float = params.DEFAULT_CABLE_DIAMETER
    ea_given: bool = False

    #: Keys of [cable_defaults] and of a [[cable]], each with its check and the paper's value.
    DEFAULTS: ClassVar[dict] = {
        "t_min": (_at_least(number, 0.0, "N", False), 0.0),
        "t_max": (_at_least(_finite_or_inf, 0.0, "N", True), math.inf),
        "E": (_at_least(number, 0.0, "Pa", True), params.DEFAULT_YOUNG_MODULUS),
        "diameter": (_at_least(number, 0.0, "m", True), params.DEFAULT_CABLE_DIAMETER),
        "EA": (_at_least(number, 0.0, "N", True), None),
        "damping": (_at_least(number, 0.0, "N.s/m", False), params.DEFAULT_CABLE_DAMPING),
        "law": (one_of(*CABLE_LAWS), next(iter(CABLE_LAWS))),
        "drum_radius": (_at_least(number, 0.0, "m/rad", True), params.DEFAULT_DRUM_RADIUS),
        "winch_inertia": (_at_least(number, 0.0, "kg.m2", True), params.DEFAULT_WINCH_INERTIA),
        "viscous_friction": (_at_least(number, 0.0, "N.m.s/rad", False),
                             params.DEFAULT_VISCOUS_FRICTION),
        "torque_limit": (_at_least(_finite_or_inf, 0.0, "N.m", True), math.inf),
    }
    OWN_KEYS: ClassVar[tuple] = ("name", "exit_point", "attachment")


@dataclass(frozen=True)
class RobotDescription:
    """A robot description file, checked.

    Attributes
    ----------
    name, source : str
        The robot's name and where its data come from.
    model : str
        ``point`` or ``rigid``.
    gravity : float
        Gravity acceleration g [m/s^2], along -z.
    mass : float
        Platform (and payload) mass [kg].
    centre_of_mass : tuple or None
        Rigid only: in platform axes [m].
    inertia : tuple or None
        Rigid only: 3 x 3 inertia about the centre of mass, platform axes [kg.m2].
    cables : tuple of CableData
        In the order of the winches.
    poses : dict
        Name -> pose (3 numbers [m]; rigid: 6, the last three angles [rad]).
    file : str
        The file it was read from.
    """

    name: str
    source: str
    model: str
    gravity: float
    mass: float
    centre_of_mass: tuple | None
    inertia: tuple | None
    cables: tuple
    poses: dict = field(default_factory=dict)
    file: str = ""

    @property
    def n_cables(self) -> int:
        return len(self.cables)

    @property
    def exit_points(self) -> tuple:
        return tuple(c.exit_point for c in self.cables)

    def pose(self, name: str) -> tuple:
        """The named pose; a :class:`RobotFileError` naming the poses there are otherwise."""
        try:
            return self.poses[name]
        except KeyError:
            raise RobotFileError(f"{self.file}: [poses]: no pose named '{name}'; the file has "
                                 f"{', '.join(self.poses) or 'none'}") from None


_TOP_KEYS = ("name", "source", "model", "gravity", "platform", "cable_defaults", "cable", "poses")
_PLATFORM_KEYS = {"point": ("mass",), "rigid": ("mass", "centre_of_mass", "inertia")}


def _platform(top: Table, model: str) -> tuple:
    allowed = _PLATFORM_KEYS.get(model, _PLATFORM_KEYS["rigid"])
    table = top.sub("platform", _PLATFORM_KEYS["rigid"])
    for key in table.data:
        if key in _PLATFORM_KEYS["rigid"] and key not in allowed:
            table.fail(key, f"is for model = \"rigid\" only; this robot's model is \"{model}\"")
    mass = table.read("mass", _at_least(number, 0.0, "kg", True), params.DEFAULT_MASS)
    if model != "rigid":
        return mass, None, None
    com = table.read("centre_of_mass", point3, (0.0, 0.0, 0.0))
    inertia = table.read("inertia", matrix3, None)
    if "inertia" not in table:
        table.fail("inertia", "missing; a rigid platform needs its 3 x 3 inertia [kg.m2] about "
                              "its centre of mass")
    elif inertia is not None:
        if any(abs(inertia[i][j] - inertia[j][i]) > 1e-12 * max(1.0, abs(inertia[i][j]))
               for i in range(3) for j in range(i)):
            table.fail("inertia", f"{[list(r) for r in inertia]} is not symmetric")
        elif not positive_definite(inertia):
            table.fail("inertia", f"{[list(r) for r in inertia]} is not positive definite")
    return mass, com, inertia


class CableDefaults(NamedTuple):
    """The [cable_defaults] table: every key's value (the paper's where the table has none),
    and the keys the table gives."""

    values: dict
    given: frozenset


def _cable_defaults(top: Table) -> CableDefaults:
    table = top.sub("cable_defaults", CableData.DEFAULTS)
    values = {key: table.read(key, check, default)
              for key, (check, default) in CableData.DEFAULTS.items()}
    return CableDefaults(values, frozenset(table.data))


class AxialRigidity(NamedTuple):
    """A cable's EA [N], and whether the file gave it (else it is E and diameter's)."""

    ea: float
    given: bool


def _axial_rigidity(table: Table, values: dict, given: set) -> AxialRigidity:
    """EA [N]: given, or from E and diameter (``params.cable_stiffness_product``)."""
    if "EA" in given and given & {"E", "diameter"}:
        table.fail("EA", "give either EA or E and diameter, not both")
    if values["EA"] is not None and "EA" in given:
        return AxialRigidity(values["EA"], True)
    return AxialRigidity(params.cable_stiffness_product(values["E"], values["diameter"]), False)


def _cables(top: Table, model: str, defaults: CableDefaults) -> tuple:
    entries = top.data.get("cable", [])
    problems = top.problems
    if not isinstance(entries, list):
        top.fail("cable", "must be an array of tables ([[cable]]), one per cable")
        entries = []
    out = []
    for k, entry in enumerate(entries, start=1):
        table = Table(problems, f"[[cable]] {k}", entry, (*CableData.OWN_KEYS, *CableData.DEFAULTS))
        values = {key: table.read(key, check, defaults.values[key])
                  for key, (check, _paper) in CableData.DEFAULTS.items()}
        given = set(table.data)
        # EA given in [cable_defaults] counts unless the cable sets E or diameter itself.
        inherited = {"EA"} if "EA" in defaults.given and not given & {"E", "diameter"} else set()
        ea = _axial_rigidity(table, values, given | inherited)
        if values["t_min"] > values["t_max"]:
            table.fail("t_min", f"{values['t_min']!r} N is above t_max = {values['t_max']!r} N; "
                                "t_min must be <= t_max")
        exit_point = table.read("exit_point", point3, None)
        if "exit_point" not in table:
            table.fail("exit_point", "missing; every cable needs the point [m] where it leaves "
                                     "the frame")
        attachment = table.read("attachment", point3, None)
        if model == "rigid" and "attachment" not in table:
            table.fail("attachment", "missing; on a rigid platform every cable needs its "
                                     "attachment point [m] in platform axes")
        elif model == "point" and "attachment" in table:
            table.fail("attachment", "is for model = \"rigid\" only: a point-mass platform has "
                                     "every cable attached at the point")
        name = table.read("name", text, str(k))
        out.append(CableData(name=name, exit_point=exit_point, attachment=attachment,
                             t_min=values["t_min"], t_max=values["t_max"], ea=ea.ea,
                             young_modulus=values["E"], diameter=values["diameter"],
                             ea_given=ea.given,
                             damping=values["damping"], law=values["law"],
                             drum_radius=values["drum_radius"],
                             winch_inertia=values["winch_inertia"],
                             viscous_friction=values["viscous_friction"],
                             torque_limit=values["torque_limit"]))
    return tuple(out)


def _cable_set_problems(problems: Problems, model: str, cables: tuple) -> None:
    need = MIN_CABLES.get(model, 3)
    if len(cables) < need:
        problems.add("[[cable]]", f"{len(cables)} cable(s); a {model} platform needs at least "
                                  f"{need}")
    seen: dict = {}
    for k, c in enumerate(cables, start=1):
        if c.exit_point is None:
            continue
        if c.exit_point in seen:
            problems.add(f"[[cable]] {k} exit_point", f"{list(c.exit_point)} is also the exit "
                         f"point of [[cable]] {seen[c.exit_point]}; exit points must differ")
        seen.setdefault(c.exit_point, k)
    names = [c.name for c in cables]
    for k, name in enumerate(names, start=1):
        if names.index(name) != k - 1:
            problems.add(f"[[cable]] {k} name", f"'{name}' is also the name of [[cable]] "
                         f"{names.index(name) + 1}; names must differ")


def _poses(top: Table, model: str) -> dict:
    table = top.sub("poses")
    size = 6 if model == "rigid" else 3
    what = "x, y, z [m], roll, pitch, yaw [rad]" if size == 6 else "x, y, z [m]"
    out = {}
    for name, value in table.data.items():
        if (not isinstance(value, list) or len(value) != size
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            table.fail(name, f"expected a list of {size} numbers ({what}), got {value!r}")
        elif not all(math.isfinite(v) for v in value):
            table.fail(name, f"{value!r}: not a finite number in every place")
        else:
            out[name] = tuple(float(v) for v in value)
    return out


def parse_robot(data: dict, source: str = "<robot>") -> RobotDescription:
    """Check the table of a robot description file and build its :class:`RobotDescription`.

    Raises
    ------
    RobotFileError
        With every problem of the file, one line each.
    """
    problems = Problems(source, RobotFileError)
    top = Table(problems, "top level", data, _TOP_KEYS)
    model = top.read("model", one_of(*MODELS), "point")
    name = top.read("name", text, Path(source).stem)
    provenance = top.read("source", text, "")
    gravity = top.read("gravity", _at_least(number, 0.0, "m/s2", True), params.DEFAULT_GRAVITY)
    mass, com, inertia = _platform(top, model)
    defaults = _cable_defaults(top)
    cables = _cables(top, model, defaults)
    _cable_set_problems(problems, model, cables)
    poses = _poses(top, model)
    problems.raise_if_any()
    return RobotDescription(name=name, source=provenance, model=model, gravity=gravity,
                            mass=mass, centre_of_mass=com, inertia=inertia, cables=cables,
                            poses=poses, file=source)


def load_robot(path) -> RobotDescription:
    """Read and check the robot description file ``path``."""
    path = Path(path)
    return parse_robot(read_toml(path, "robot", RobotFileError), source=str(path))


def robot_params(robot: RobotDescription, l0=(0.0, 0.0, 0.0)) -> params.RobotParams:
    """The physics' :class:`~components.physics.params.RobotParams` of a three-cable point-mass
    robot whose cables share one axial rigidity and damping (what today's FMUs model), with the
    unstretched lengths ``l0`` [m].

    Raises
    ------
    RobotFileError
        Naming each way the robot goes beyond that.
    """
    problems = Problems(robot.file, RobotFileError)
    if robot.model != "point":
        problems.add("model", f"\"{robot.model}\": the FMUs model a point-mass platform only")
    if robot.n_cables != 3:
        problems.add("[[cable]]", f"{robot.n_cables} cables: the FMUs model 3")
    for key, attr in (("EA", "ea"), ("damping", "damping")):
        if len({getattr(c, attr) for c in robot.cables}) > 1:
            problems.add(f"[[cable]] {key}", "differs between cables: the FMUs take one value "
                         "for every cable")
    problems.raise_if_any()
    cables = robot.cables
    return params.RobotParams(b=robot.exit_points, mass=robot.mass, gravity=robot.gravity,
                              es=cables[0].ea, r=[c.drum_radius for c in cables],
                              inertia=[c.winch_inertia for c in cables],
                              friction=[c.viscous_friction for c in cables],
                              damping=cables[0].damping, l0=l0)


def shipped_robot(name: str) -> Path | None:
    """The file of the shipped robot ``name`` (``robots/<name>.toml``), or None."""
    import importlib.resources
    path = Path(str(importlib.resources.files("orchestrator.robots") / f"{name}.toml"))
    return path if path.is_file() else None


#: The keys of the FMUs' robot data (``components/robot_data.py``'s ROBOT), in its order.
FMU_ROBOT_KEYS = ("name", "source", "exit_points", "mass", "gravity", "E", "diameter", "damping",
                  "drum_radius", "winch_inertia", "viscous_friction", "torque_limit", "t_min",
                  "t_max")


class FmuRobot(NamedTuple):
    """The robot data the FMUs are built for (``components/robot_data.py``'s ROBOT, same keys),
    and what was converted on the way (one line each, naming the file and the key)."""

    data: dict
    notes: tuple


def fmu_robot(robot: RobotDescription) -> FmuRobot:
    """The FMUs' robot data (:data:`FMU_ROBOT_KEYS`) of a robot description.

    The FMUs model a point-mass platform on N >= 3 cables of one material: E, diameter (or EA)
    and damping the same for every cable. A cable given by its EA gets E = EA / (pi d^2 / 4)
    with its diameter (the file's or the default), which ``notes`` says.

    Raises
    ------
    RobotFileError
        With one line per way the robot goes beyond what the FMUs model.
    """
    problems = Problems(robot.file, RobotFileError)
    if robot.model != "point":
        problems.add("model", f"\"{robot.model}\": the FMUs model a point-mass platform only "
                     "(model = \"point\")")
    cables = robot.cables
    differ = set()
    for key, attr in (("E", "young_modulus"), ("diameter", "diameter"), ("EA", "ea"),
                      ("damping", "damping")):
        values = [getattr(c, attr) for c in cables]
        if len(set(values)) > 1 and not (key == "EA" and differ):  # EA: E's or d's consequence
            differ.add(key)
            listed = ", ".join(f"{c.name}: {v!r}" for c, v in zip(cables, values))
            problems.add(f"[[cable]] {key}", f"differs between cables ({listed}); the FMUs take "
                         "one cable material for every cable")
    problems.raise_if_any()
    first = cables[0]
    notes = ()
    modulus = first.young_modulus
    if first.ea_given:
        area = math.pi * (0.5 * first.diameter) ** 2
        modulus = first.ea / area
        notes = (f"{robot.file}: [[cable]] EA: {first.ea!r} N is given; the FMUs take E and "
                 f"diameter: E = EA / (pi d^2 / 4) = {modulus!r} Pa with d = "
                 f"{first.diameter!r} m",)
    data = {"name": robot.name, "source": robot.source,
            "exit_points": tuple(c.exit_point for c in cables), "mass": robot.mass,
            "gravity": robot.gravity, "E": modulus, "diameter": first.diameter,
            "damping": first.damping,
            **{key: tuple(getattr(c, key) for c in cables)
               for key in ("drum_radius", "winch_inertia", "viscous_friction", "torque_limit",
                           "t_min", "t_max")}}
    return FmuRobot({key: data[key] for key in FMU_ROBOT_KEYS}, notes)
