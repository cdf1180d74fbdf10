"""The parts of an FMU the static rules look at: its archive members and its raw model description.

The model description is read with lxml exactly as written (no defaults filled in by an
importer), so that a rule can tell an attribute that is absent from one that has its default
value.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from lxml import etree

from ..core.archive import READ_ERRORS, EntryProblem, damaged_entries, unsafe_entries

#: Element names of the type of a ScalarVariable (FMI 2.0 §2.2.7).
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
#: Base data type of each type: value references are unique per base type (FMI 2.0 §2.2.7).
BASE_TYPE = {"Real": "Real", "Integer": "Integer", "Enumeration": "Integer",
             "Boolean": "Boolean", "String": "String"}


class ArchiveError(Exception):
    """The file is not a readable FMU; the message says why.

    Attributes
    ----------
    unsafe : list of EntryProblem
        The archive's unsafe entries, when it could be opened (see :mod:`orchestrator.core.archive`).
    """

    def __init__(self, message: str, unsafe=()):
        super().__init__(message)
        self.unsafe = list(unsafe)


@dataclass
class Variable:
    """One ScalarVariable as written in modelDescription.xml.

    ``causality`` and ``variability`` carry the standard's defaults (``local``,
    ``continuous``) when absent; ``initial`` is ``None`` when absent.
    """

    index: int
    name: str
    line: int
    vr: int | None
    type: str | None
    causality: str
    variability: str
    initial: str | None
    start: str | None
    unit: str | None
    display_unit: str | None
    declared_type: str | None
    min: str | None
    max: str | None
    derivative: str | None
    description: str | None
    explicit_variability: bool = True

    @property
    def base_type(self) -> str | None:
        return BASE_TYPE.get(self.type)


@dataclass
class SimpleType:
    """One TypeDefinitions/SimpleType (FMI 2.0 §2.2.3)."""

    name: str
    type: str | None
    unit: str | None
    display_unit: str | None
    min: str | None
    max: str | None


@dataclass
class Unknown:
    """One ``Unknown`` of ModelStructure/Outputs, Derivatives or InitialUnknowns (§2.2.8)."""

    index: str | None
    dependencies: list[str] | None
    kinds: list[str] | None
    line: int


@dataclass
class Model:
    """An FMU opened for checking.

    Attributes
    ----------
    members : list of str
        Names of the ZIP archive's members.
    unsafe : list of EntryProblem
        Members that must not be extracted (absolute, ``..``, symbolic link, ...).
    damaged : list of EntryProblem
        Members whose data cannot be read back.
    root : lxml element
        The ``fmiModelDescription`` element.
    interfaces : dict
        ``"CoSimulation"`` / ``"ModelExchange"`` -> dict of that element's attributes.
    """

    path: Path
    members: list[str]
    root: etree._Element
    interfaces: dict[str, dict[str, str]]
    variables: list[Variable] = field(default_factory=list)
    simple_types: dict[str, SimpleType] = field(default_factory=dict)
    units: dict[str, list[str]] = field(default_factory=dict)
    outputs: list[Unknown] | None = None
    derivatives: list[Unknown] | None = None
    initial_unknowns: list[Unknown] | None = None
    unsafe: list[EntryProblem] = field(default_factory=list)
    damaged: list[EntryProblem] = field(default_factory=list)

    def read(self, member: str) -> bytes:
        """Bytes of one archive member."""
        with zipfile.ZipFile(self.path) as z:
            return z.read(member)

    def variable_at(self, index) -> Variable | None:
        """The variable with the 1-based ScalarVariable ``index`` (a str or int), or None."""
        try:
            i = int(index)
        except (TypeError, ValueError):
            return None
        return self.variables[i - 1] if 1 <= i <= len(self.variables) else None


def _split(text):
    return None if text is None else text.split()


def _unknowns(root, element) -> list[Unknown] | None:
    node = root.find(f"ModelStructure/{element}")
    if node is None:
        return None
    return [Unknown(u.get("index"), _split(u.get("dependencies")), _split(u.get("dependenciesKind")),
                    u.sourceline or 0) for u in node.findall("Unknown")]


def open_fmu(path: Path) -> Model:
    """Open an FMU's archive and parse its model description.

    Raises
    ------
    ArchiveError
        The path is missing, a folder, not a ZIP archive, cannot be read, or has no
        well-formed ``modelDescription.xml`` at its root.
    """
    if not path.exists():
        raise ArchiveError("file does not exist")
    if path.is_dir():
        raise ArchiveError("is a folder, not an FMU file")
    if not zipfile.is_zipfile(path):
        raise ArchiveError("not an FMU (the file is not a ZIP archive)")
    try:
        with zipfile.ZipFile(path) as z:
            members = z.namelist()
            unsafe = unsafe_entries(z.infolist())
            if "modelDescription.xml" not in members:
                raise ArchiveError("the archive has no modelDescription.xml at its root", unsafe)
            try:
                xml = z.read("modelDescription.xml")
            except READ_ERRORS as exc:
                raise ArchiveError(f"modelDescription.xml cannot be read: {exc}", unsafe) from None
            damaged = damaged_entries(z)
    except READ_ERRORS as exc:
        raise ArchiveError(f"the archive cannot be read: {exc}") from None
    try:
        root = etree.fromstring(xml, etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as exc:
        raise ArchiveError(f"modelDescription.xml is not well-formed XML: {exc}", unsafe) from None
    interfaces = {tag: dict(root.find(tag).attrib) for tag in ("CoSimulation", "ModelExchange")
                  if root.find(tag) is not None}
    return Model(path, members, root, interfaces, unsafe=unsafe, damaged=damaged)


def parse_model(model: Model) -> None:
    """Fill ``model``'s variables, types, units and model structure from its XML."""
    root = model.root
    for unit in root.findall("UnitDefinitions/Unit"):
        model.units[unit.get("name")] = [d.get("name") for d in unit.findall("DisplayUnit")]
    for st in root.findall("TypeDefinitions/SimpleType"):
        elem = next((c for c in st if c.tag in TYPES), None)
        get = elem.get if elem is not None else (lambda _k: None)
        model.simple_types[st.get("name")] = SimpleType(
            st.get("name"), elem.tag if elem is not None else None, get("unit"),
            get("displayUnit"), get("min"), get("max"))
    for i, sv in enumerate(root.findall("ModelVariables/ScalarVariable"), start=1):
        elem = next((c for c in sv if c.tag in TYPES), None)
        get = elem.get if elem is not None else (lambda _k: None)
        vr = sv.get("valueReference")
        model.variables.append(Variable(
            index=i, name=sv.get("name") or f"#{i}", line=sv.sourceline or 0,
            vr=int(vr) if vr is not None and vr.isdigit() else None,
            type=elem.tag if elem is not None else None,
            causality=sv.get("causality", "local"),
            variability=sv.get("variability", "continuous"),
            initial=sv.get("initial"), start=get("start"), unit=get("unit"),
            display_unit=get("displayUnit"), declared_type=get("declaredType"),
            min=get("min"), max=get("max"), derivative=get("derivative"),
            description=sv.get("description"),
            explicit_variability=sv.get("variability") is not None))
    model.outputs = _unknowns(root, "Outputs")
    model.derivatives = _unknowns(root, "Derivatives")
    model.initial_unknowns = _unknowns(root, "InitialUnknowns")


def effective(model: Model, v: Variable, attribute: str):
    """A variable's ``unit``, ``display_unit``, ``min`` or ``max``, else its declared type's."""
    own = getattr(v, attribute)
    if own is not None:
        return own
    st = model.simple_types.get(v.declared_type) if v.declared_type else None
    return getattr(st, attribute) if st is not None else None
