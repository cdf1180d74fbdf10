"""The FMI 3.0 co-simulation FMUs, made from the FMI 2.0 ones that :mod:`components.build` builds.

An FMI 3.0 FMU of ours is its FMI 2.0 twin with another model description: the same slave, the
same package and embedded runtime under ``resources/``, and the same front end binary, which
exports the FMI 3.0 functions too (``components/native/fmi3_api.c``), moved to FMI 3.0's
platform folders (``binaries/x86_64-linux``, ``binaries/x86_64-windows``).

The FMI 3.0 description is written from the FMI 2.0 one, which is itself written from the
slaves' variable declarations (:class:`components.fmi_support.VariableTable` and
:func:`components.fmi_support.complete_model_description`): every variable keeps its name, value
reference, causality, variability, start, unit, bounds and description, and every dependency of
``<ModelStructure>`` is kept (FMI 2.0's ModelVariables indices become value references), so the
two descriptions cannot tell different stories. FMI 3.0 adds the independent variable ``time``
(the first unused value reference), which the front end serves itself (``independent`` in the
variable table). Arrays stay scalarised, ``name[i]`` per element (docs/fmus.md says why).
This module runs at build time only; no FMU carries it.
"""
from __future__ import annotations

import io
import zipfile
from pathlib import Path
from xml.etree import ElementTree
from xml.etree.ElementTree import Element, SubElement

#: ``--fmi`` choice -> the FMI versions built.
FMI_CHOICES = {"2": (2,), "3": (3,), "both": (2, 3)}
#: Where the FMI 3.0 FMUs go, below the output folder.
FMI3_FOLDER = "fmi3"
#: FMI 2.0 platform folder -> FMI 3.0 platform tuple (the front end's binaries).
PLATFORMS = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}
#: FMI 2.0 type element -> FMI 3.0 variable element.
TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String",
         "Enumeration": "Enumeration"}
#: The CoSimulation capabilities: only these are declared true (fmi3_api.c refuses the others).
CAPABILITIES = {"canHandleVariableCommunicationStepSize": "true",
                "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
                "canBeInstantiatedOnlyOncePerProcess": "false",
                "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
                "providesPerElementDependencies": "false", "maxOutputDerivativeOrder": "0",
                "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
                "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
                "providesEvaluateDiscreteStates": "false"}
#: The root's attributes FMI 3.0 keeps from FMI 2.0 (``guid`` becomes ``instantiationToken``).
ROOT_ATTRIBUTES = ("modelName", "description", "author", "version", "copyright", "license",
                   "generationTool", "generationDateAndTime", "variableNamingConvention")
#: The typed element's attributes FMI 3.0 keeps (on the variable itself).
VALUE_ATTRIBUTES = ("declaredType", "quantity", "unit", "displayUnit", "relativeQuantity",
                    "min", "max", "nominal", "unbounded", "start")
#: The name, unit and description of the independent variable.
TIME = ("time", "s", "the simulation time (the communication point)")


class Fmi3Error(ValueError):
    """An FMI 2.0 description or FMU that cannot be made into FMI 3.0 (the message names the
    FMU or variable at fault)."""


def fmi_versions(choice: str) -> tuple[int, ...]:
    """The FMI versions ``--fmi`` asks for.

    Raises
    ------
    Fmi3Error
        For a choice other than ``2``, ``3`` and ``both``.
    """
    try:
        return FMI_CHOICES[str(choice)]
    except KeyError:
        raise Fmi3Error(f"--fmi {choice!r}: allowed are {', '.join(FMI_CHOICES)}") from None


def time_value_reference(fmi2_root: Element) -> int:
    """The value reference of ``time``: the first one after every FMI 2.0 variable's."""
    return 1 + max((int(sv.get("valueReference")) for sv in fmi2_root.find("ModelVariables")),
                   default=-1)


def _variable(sv: Element) -> Element:
    """The FMI 3.0 element of one FMI 2.0 ScalarVariable."""
    typed = next((c for c in sv if c.tag in TYPES), None)
    if typed is None:
        raise Fmi3Error(f"variable {sv.get('name')!r} has no type element of {', '.join(TYPES)}")
    tag = TYPES[typed.tag]
    attrib = {k: sv.get(k) for k in ("name", "valueReference", "description", "causality",
                                     "variability", "initial") if sv.get(k) is not None}
    if tag != "Float64" and attrib.get("variability", "continuous") == "continuous":
        attrib["variability"] = "discrete"  # FMI 3.0: only Float variables are continuous
    attrib.update({k: typed.get(k) for k in VALUE_ATTRIBUTES
                   if typed.get(k) is not None and not (tag == "String" and k == "start")})
    element = Element(tag, attrib)
    if tag == "String" and typed.get("start") is not None:  # FMI 3.0: <Start value=.../>
        SubElement(element, "Start", {"value": typed.get("start")})
    return element


def model_description(fmi2_xml: bytes) -> bytes:
    """The FMI 3.0 model description of an FMU whose FMI 2.0 description is ``fmi2_xml``.

    Raises
    ------
    Fmi3Error
        If the FMI 2.0 description has no co-simulation element, a variable without a type,
        or a ModelStructure index that names no variable.
    """
    root2 = ElementTree.fromstring(fmi2_xml)
    cs2 = root2.find("CoSimulation")
    if cs2 is None:
        raise Fmi3Error(f"{root2.get('modelName')}: the FMI 2.0 description has no <CoSimulation>")
    attrib = {"fmiVersion": "3.0", "modelName": root2.get("modelName"),
              "instantiationToken": root2.get("guid")}
    attrib.update({k: root2.get(k) for k in ROOT_ATTRIBUTES[1:] if root2.get(k) is not None})
    root = Element("fmiModelDescription", attrib)
    cs = SubElement(root, "CoSimulation", {"modelIdentifier": cs2.get("modelIdentifier"),
                                           "needsExecutionTool": cs2.get("needsExecutionTool",
                                                                         "false")})
    cs.attrib.update(CAPABILITIES)

    units = root2.find("UnitDefinitions")
    units = Element("UnitDefinitions") if units is None else units
    if not any(u.get("name") == TIME[1] for u in units):
        SubElement(SubElement(units, "Unit", {"name": TIME[1]}), "BaseUnit", {"s": "1"})
        units[:] = sorted(units, key=lambda u: u.get("name"))
    root.append(units)
    types = root2.find("TypeDefinitions")
    if types is not None:
        node = SubElement(root, "TypeDefinitions")
        for simple in types:
            enumeration = simple.find("Enumeration")
            if enumeration is None:
                raise Fmi3Error(f"type {simple.get('name')!r}: only Enumeration types are known")
            kind = SubElement(node, "EnumerationType",
                              {k: v for k, v in simple.attrib.items() if k in ("name", "description")})
            for item in enumeration:
                SubElement(kind, "Item", dict(item.attrib))
    categories = root2.find("LogCategories")
    if categories is not None:
        node = SubElement(root, "LogCategories")
        for category in categories:
            SubElement(node, "Category", {k: v.replace("fmi2", "fmi3")
                                          for k, v in category.attrib.items()})
    experiment = root2.find("DefaultExperiment")
    if experiment is not None:
        SubElement(root, "DefaultExperiment", dict(experiment.attrib))

    variables2 = list(root2.find("ModelVariables"))
    time_vr = time_value_reference(root2)
    variables = SubElement(root, "ModelVariables")
    SubElement(variables, "Float64", {"name": TIME[0], "valueReference": str(time_vr),
                                      "description": TIME[2], "causality": "independent",
                                      "variability": "continuous", "unit": TIME[1]})
    variables.extend(_variable(sv) for sv in variables2)

    def vr_of(index: str, where: str) -> str:
        k = int(index)
        if not 1 <= k <= len(variables2):
            raise Fmi3Error(f"{root2.get('modelName')}: ModelStructure/{where} index {index} "
                            f"names no variable (1..{len(variables2)})")
        return variables2[k - 1].get("valueReference")

    structure = SubElement(root, "ModelStructure")
    for where, tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        node = root2.find(f"ModelStructure/{where}")
        for unknown in node if node is not None else ():
            attrib = {"valueReference": vr_of(unknown.get("index"), where)}
            deps = unknown.get("dependencies")
            if deps is not None:
                attrib["dependencies"] = " ".join(vr_of(d, where) for d in deps.split())
            if unknown.get("dependenciesKind") is not None:
                attrib["dependenciesKind"] = unknown.get("dependenciesKind")
            SubElement(structure, tag, attrib)
    for element in root.iter():  # the FMI 2.0 layout of copied elements goes
        element.text = element.tail = None
    ElementTree.indent(root, "  ")
    return ElementTree.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def variable_table(fmi2_table: str, fmi3_xml: bytes) -> str:
    """The front end's variable table of the FMI 3.0 FMU: the FMI 2.0 FMU's (the same variables
    in the same order), with ``independent VR``, the value reference of ``time``."""
    root = ElementTree.fromstring(fmi3_xml)
    (time,) = [v for v in root.find("ModelVariables") if v.get("causality") == "independent"]
    return fmi2_table + f"independent\t{time.get('valueReference')}\n"


def write_fmu(fmi2_fmu: Path, out: Path, variables_member: str, binary_kind_member: str) -> Path:
    """Write the FMI 3.0 FMU ``out`` from the FMI 2.0 FMU ``fmi2_fmu`` (built with the C front
    end); return ``out``.

    Raises
    ------
    Fmi3Error
        If ``fmi2_fmu`` ships pythonfmu's binary (which has no FMI 3.0 functions) or its
        description cannot be made into FMI 3.0.
    """
    with zipfile.ZipFile(fmi2_fmu) as z:
        members = {info.filename: z.read(info) for info in z.infolist()}
    if members.get(binary_kind_member) != b"loader":
        raise Fmi3Error(f"{fmi2_fmu.name}: FMI 3.0 needs the C front end, and this FMU ships "
                        "pythonfmu's binary (no C compiler)")
    xml = model_description(members["modelDescription.xml"])
    written = {}
    for name, data in members.items():
        parts = name.split("/")
        if parts[0] == "binaries" and len(parts) == 3:
            if parts[1] not in PLATFORMS:
                raise Fmi3Error(f"{fmi2_fmu.name}: {name}: no FMI 3.0 platform for {parts[1]}")
            name = f"binaries/{PLATFORMS[parts[1]]}/{parts[2]}"
        written[name] = data
    written["modelDescription.xml"] = xml
    written[variables_member] = variable_table(members[variables_member].decode(), xml).encode()
    out.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in written.items():
            info = zipfile.ZipInfo(name, date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o755 if name.endswith((".so", ".dll")) else 0o644) << 16
            z.writestr(info, data)
    tmp = out.with_suffix(".fmu.tmp")
    tmp.write_bytes(buffer.getvalue())
    tmp.replace(out)
    return out
