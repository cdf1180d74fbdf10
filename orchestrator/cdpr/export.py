"""Export a scenario for other co-simulation tools: an SSP 1.0 archive and an OSP system structure.

Every value the orchestrator resolves at run time is written as a plain number: the plant's
``q_init[i]`` and ``l0[i]`` (read from the reference FMU after its initialization, as the
orchestrator's init couplings do), the reference model choice and the gains. Another tool then
starts from the same equilibrium without knowing about init couplings, which neither libcosim
nor fmpy's SSP runner nor fmu-manipulation-toolbox can express.

The SSD keeps the literal prefixes ``ssd:``, ``ssc:`` and ``ssv:`` and a type element in every
connector (libcosim's SSP parser needs both), declares as input connectors only inputs that
are connected (fmpy 0.3.32's SSP runner miswires an unconnected declared input), and carries
the fixed step size twice: for libcosim in the default experiment's OSP annotation, for
OMSimulator in its own annotation on the system (without which it does not run the system).

The FMUs packed into both files declare their Enumeration variables (the reference FMU's
``model``) as the Integers they are set with (:func:`portable_fmu`): libcosim 0.0.6 ignores FMI
2.0 Enumeration variables (its ``src/cosim/fmi/v2/fmu.cpp``: "FMI 2.0 Enumeration variable
type not supported, variable with name ... will be ignored") and then refuses a system that
sets one ("No such variable: reference:model"). Only the model description changes: the
binary, the value references, the values and fmi2SetInteger are those of the Enumeration.

A system with an FMI 3.0 FMU (``[simulation] fmi = 3``, or one named in ``[fmus]``) is exported
as the SSP only, its FMUs packed as they are: libcosim (0.0.6, the OSP route) loads FMI 1.0 and
2.0 FMUs only. The SSD is the same as for the FMI 2.0 FMUs, its connector and parameter types
the SSP 1.0 ones of the FMI 3.0 types (Float64: Real, Int32: Integer).
"""
from __future__ import annotations

import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path

from lxml import etree

from ..core.errors import CosimError
from ..core.protocol import base_type
from .outputs import claim_output
from .runner import prepare
from .scenario import Scenario
from ..core.system import System

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
      "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"}
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
#: Outputs exposed as connectors besides the connected ones (what the comparison reads).
OBSERVED = {"reference": [f"x_rg[{i}]" for i in (1, 2, 3)],
            "plant": [f"x[{i}]" for i in (1, 2, 3)] + [f"q[{i}]" for i in (1, 2, 3)]}


@dataclass(frozen=True)
class ResolvedRun:
    """A scenario with everything resolved to plain values.

    Attributes
    ----------
    system : System
        FMUs and connections.
    parameters : dict
        Instance -> {variable: value}, including the resolved initial values.
    types : dict
        Instance -> {variable: its FMI 2.0 base type (SSP 1.0's): Real, Integer, Boolean,
        String or Enumeration}.
    scenario : Scenario
        The source scenario.
    fmi : dict
        Instance -> the FMI version of its FMU (2 or 3).
    """

    system: System
    parameters: dict
    types: dict
    scenario: Scenario
    fmi: dict

    @property
    def has_fmi3(self) -> bool:
        """Whether an FMU of the system is an FMI 3.0 one (then there is no OSP export)."""
        return 3 in self.fmi.values()


def resolve(scenario: Scenario, fmu_dir) -> ResolvedRun:
    """Resolve a scenario's parameters and its init couplings to plain values.

    The system is initialized exactly as a run initializes it, and the values the init
    couplings copy (the plant's q_init and l0) are added to the parameters.
    """
    execution = prepare(scenario, fmu_dir, out_csv=None, progress=False)
    parameters = {inst: dict(values) for inst, values in execution.parameters.items()}
    for key, value in execution.initial_values().items():
        inst, _, name = key.partition(".")
        parameters[inst][name] = value
    types = {inst: {n: base_type(v.type) for n, v in slave.fmu.variables.items()}
             for inst, slave in execution.slaves.items()}
    fmi = {inst: slave.fmi for inst, slave in execution.slaves.items()}
    return ResolvedRun(execution.system, parameters, types, scenario, fmi)


def _text(value, kind: str) -> str:
    if kind == "Boolean":
        return "true" if value else "false"
    if kind in ("Integer", "Enumeration"):
        return str(int(value))
    return repr(float(value))


def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{NS[prefix]}}}{local}"


def _sub(parent, tag, **attrs):
    return etree.SubElement(parent, _q(tag), {k: str(v) for k, v in attrs.items()})


def _omsimulator_master(system, step_size: float) -> None:
    """Annotate an ssd:System with OMSimulator's fixed-step master at ``step_size`` [s].

    OMSimulator (v3.0.0) runs a system only with such an annotation: without one it reports
    "[NewSystem] internal error" and aborts.
    """
    annotation = _sub(_sub(system, "ssd:Annotations"), "ssc:Annotation", type="org.openmodelica")
    info = _sub(_sub(annotation, "oms:Annotations"), "oms:SimulationInformation")
    _sub(info, "oms:FixedStepMaster", description="oms-ma", stepSize=repr(step_size))


def build_ssd(run: ResolvedRun) -> etree._Element:
    """The SystemStructure.ssd of a resolved run (SSP 1.0)."""
    sim = run.scenario.simulation
    root = etree.Element(_q("ssd:SystemStructureDescription"), version="1.0",
                         name=run.scenario.name, nsmap=NS)
    system = _sub(root, "ssd:System", name="cdpr")
    elements = _sub(system, "ssd:Elements")
    for inst in run.system.order:
        comp = _sub(elements, "ssd:Component", name=inst, type="application/x-fmu-sharedlibrary",
                    source=f"resources/{Path(run.system.fmus[inst]).name}")
        ports = [(c.source_var, "output") for c in run.system.connections if c.source == inst]
        ports += [(c.target_var, "input") for c in run.system.connections if c.target == inst]
        ports += [(v, "output") for v in OBSERVED.get(inst, [])]
        connectors = _sub(comp, "ssd:Connectors")
        for name, kind in dict.fromkeys(ports):
            _sub(_sub(connectors, "ssd:Connector", name=name, kind=kind),
                 f"ssc:{run.types[inst][name]}")
        if run.parameters.get(inst):
            values = _sub(_sub(_sub(comp, "ssd:ParameterBindings"), "ssd:ParameterBinding"),
                          "ssd:ParameterValues")
            params = _sub(_sub(values, "ssv:ParameterSet", version="1.0", name=inst),
                          "ssv:Parameters")
            for name, value in run.parameters[inst].items():
                kind = run.types[inst][name]
                _sub(_sub(params, "ssv:Parameter", name=name),
                     f"ssv:{'Integer' if kind == 'Enumeration' else kind}", value=_text(value, kind))
    connections = _sub(system, "ssd:Connections")
    for c in run.system.connections:
        _sub(connections, "ssd:Connection", startElement=c.source, startConnector=c.source_var,
             endElement=c.target, endConnector=c.target_var)
    _omsimulator_master(system, sim.step_size)
    experiment = _sub(root, "ssd:DefaultExperiment", startTime=repr(sim.start_time),
                      stopTime=repr(sim.stop_time))
    annotation = _sub(_sub(experiment, "ssd:Annotations"), "ssc:Annotation",
                      type="com.opensimulationplatform")
    _sub(_sub(annotation, "osp:Algorithm"), "osp:FixedStepAlgorithm",
         baseStepSize=repr(sim.step_size))
    return root


def build_osp(run: ResolvedRun) -> etree._Element:
    """The OspSystemStructure.xml of a resolved run (OSP system structure 0.1)."""
    sim = run.scenario.simulation

    def sub(parent, tag, **attrs):
        return etree.SubElement(parent, f"{{{OSP_NS}}}{tag}", {k: str(v) for k, v in attrs.items()})

    root = etree.Element(f"{{{OSP_NS}}}OspSystemStructure", version="0.1", nsmap={None: OSP_NS})
    sub(root, "StartTime").text = repr(sim.start_time)
    sub(root, "EndTime").text = repr(sim.stop_time)
    sub(root, "BaseStepSize").text = repr(sim.step_size)
    sub(root, "Algorithm").text = "fixedStep"
    simulators = sub(root, "Simulators")
    for inst in run.system.order:
        node = sub(simulators, "Simulator", name=inst, source=Path(run.system.fmus[inst]).name,
                   stepSize=repr(sim.step_size))
        if run.parameters.get(inst):
            values = sub(node, "InitialValues")
            for name, value in run.parameters[inst].items():
                kind = run.types[inst][name]
                kind = "Integer" if kind == "Enumeration" else kind
                sub(sub(values, "InitialValue", variable=name), kind, value=_text(value, kind))
    connections = sub(root, "Connections")
    for c in run.system.connections:
        conn = sub(connections, "VariableConnection")
        sub(conn, "Variable", simulator=c.source, name=c.source_var)
        sub(conn, "Variable", simulator=c.target, name=c.target_var)
    return root


def ssp_schema_problems(ssd: etree._Element) -> list[str]:
    """Problems of an SSD against the SSP 1.0 schema that ships with fmpy."""
    import fmpy
    schema = etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "ssp" / "schema" /
                                      "SystemStructureDescription.xsd"))
    return [] if schema.validate(ssd) else [str(e) for e in schema.error_log]


def export(scenario: Scenario, out_dir, fmu_dir="fmus", overwrite: bool = False) -> dict:
    """Write ``DIR/<scenario>.ssp`` and ``DIR/osp/OspSystemStructure.xml`` (FMUs beside it);
    a system with an FMI 3.0 FMU, the SSP only (libcosim runs no FMI 3.0 FMU).

    ``out_dir`` is claimed for ``export`` (:func:`~.outputs.claim_output`, with ``overwrite``):
    a folder of ``export`` holding anything else (another scenario's ``.ssp`` too) is refused.
    An ``osp/`` folder of an earlier export there is removed when no OSP is written.

    Returns
    -------
    dict
        Paths written (``osp`` None when no OSP is written), the resolved parameter values,
        and ``note``: why there is no OSP (None when there is one).

    Raises
    ------
    CosimError
        If the SSD does not validate against the SSP 1.0 schema.
    """
    out_dir = Path(out_dir)
    run = resolve(scenario, fmu_dir)
    ssd = build_ssd(run)
    problems = ssp_schema_problems(ssd)
    if problems:
        raise CosimError(f"exported SSD for '{scenario.name}' is not valid SSP 1.0: {problems[0]}")
    ssp_path = out_dir / f"{scenario.name}.ssp"
    claim_output(out_dir, "export", overwrite, inputs=[scenario.source, *run.system.fmus.values()],
                 writes=(ssp_path.name, "osp"))
    packed = {Path(path).name: (Path(path).read_bytes() if run.fmi[inst] == 3
                                else portable_fmu(Path(path).read_bytes()))
              for inst, path in run.system.fmus.items()}
    with zipfile.ZipFile(ssp_path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", etree.tostring(ssd, xml_declaration=True,
                                                         encoding="UTF-8", pretty_print=True))
        for name, data in packed.items():
            z.writestr(f"resources/{name}", data)
    osp_dir = out_dir / "osp"
    if run.has_fmi3:
        fmi3 = ", ".join(i for i, v in run.fmi.items() if v == 3)
        if osp_dir.is_dir():  # an earlier export's, which no longer matches the SSP
            shutil.rmtree(osp_dir)
        return {"ssp": str(ssp_path), "osp": None, "parameters": run.parameters,
                "note": f"no OSP system structure: the FMUs of {fmi3} are FMI 3.0 ones, which "
                        "libcosim (the OSP route) does not load; the SSP carries them"}
    osp_dir.mkdir(exist_ok=True)
    for name, data in packed.items():
        (osp_dir / name).write_bytes(data)
    osp_path = osp_dir / "OspSystemStructure.xml"
    osp_path.write_bytes(etree.tostring(build_osp(run), xml_declaration=True, encoding="UTF-8",
                                        pretty_print=True))
    return {"ssp": str(ssp_path), "osp": str(osp_path), "parameters": run.parameters,
            "note": None}


# --- the FMUs as packed ---------------------------------------------------------------------------
def integer_model_description(xml: bytes) -> bytes:
    """The model description with every Enumeration variable declared as an Integer (and the
    Enumeration types it used removed)."""
    from xml.etree import ElementTree
    root = ElementTree.fromstring(xml)
    for sv in root.find("ModelVariables"):
        if sv[0].tag == "Enumeration":
            sv[0].tag = "Integer"
            sv[0].attrib.pop("declaredType", None)
    for types in root.findall("TypeDefinitions"):
        for simple in [t for t in types if t.find("Enumeration") is not None]:
            types.remove(simple)
        if not len(types):
            root.remove(types)
    return ElementTree.tostring(root, encoding="UTF-8", xml_declaration=True)


def portable_fmu(fmu: bytes) -> bytes:
    """The FMU as the export packs it: its Enumerations declared as Integers (see the module's
    docstring), every other member as it is."""
    import io
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(fmu)) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = src.read(info)
            dst.writestr(info, integer_model_description(data)
                         if info.filename == "modelDescription.xml" else data)
    return out.getvalue()
