"""The C front end's variable table (``resources/fmi2_variables.txt``), written from the model
description; ``components/native/model_table.h`` is the contract, model_table.c reads it.
"""
from __future__ import annotations


_CAUSALITY = {"parameter": "p", "calculatedParameter": "c", "input": "i", "output": "o",
              "local": "l", "independent": "x"}
_VARIABILITY = {"constant": "c", "fixed": "f", "tunable": "t", "discrete": "d", "continuous": "n"}


def variable_table(model_description: bytes, slave: tuple[str, str] | None = None) -> str:
    """The C front end's view of a model description, one tab-separated record a line.

    ``guid GUID``, ``slave MODULE CLASS`` (the slave the front end imports, when given),
    ``category NAME`` per log category, ``var TYPE VR CAUSALITY VARIABILITY NAME`` per
    variable (TYPE R/I/E/B/S, E an Integer declared as an Enumeration; CAUSALITY and
    VARIABILITY by their first letters as in :data:`_CAUSALITY` and :data:`_VARIABILITY`, with
    FMI 2.0's defaults local and continuous),
    and ``depends INDEX [INDEX...]`` per output whose ModelStructure lists its dependencies: the
    output's index, then those of the knowns it depends on (1-based ModelVariables indices, the
    order of the ``var`` lines). An output without such a line depends on every known.
    """
    from xml.etree import ElementTree

    root = ElementTree.fromstring(model_description)
    lines = [f"guid\t{root.get('guid')}"]
    if slave is not None:
        lines.append("slave\t" + "\t".join(slave))
    lines += [f"category\t{c.get('name')}" for c in root.iter("Category")]
    types = {"Real": "R", "Integer": "I", "Enumeration": "E", "Boolean": "B", "String": "S"}
    for sv in root.find("ModelVariables"):
        kind = next(types[child.tag] for child in sv if child.tag in types)
        lines.append("\t".join(["var", kind, sv.get("valueReference"),
                                 _CAUSALITY[sv.get("causality", "local")],
                                 _VARIABILITY[sv.get("variability", "continuous")], sv.get("name")]))
    outputs = root.find("ModelStructure/Outputs")
    for unknown in outputs if outputs is not None else ():
        deps = unknown.get("dependencies")
        if deps is not None:
            lines.append("\t".join(["depends", unknown.get("index"), *deps.split()]))
    return "\n".join(lines) + "\n"
