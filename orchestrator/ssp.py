"""Build a :class:`~kafsim.orchestrator.system.SystemStructure` from an SSP 1.0 file (e.g. KafRig.ssp).

Components become :class:`~kafsim.orchestrator.fmu_slave.FmuSlave` s, connections plain connections,
and each component's inline ParameterSet its parameters. Only what KafRig.ssp uses is read:
components with FMU sources, connections, inline ParameterBindings (Real/Integer/Boolean).
"""

from __future__ import annotations

import tempfile
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

from kafsim.errors import InputError
from kafsim.orchestrator.system import SystemStructure

__all__ = ["load_ssp"]

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def load_ssp(path: str | Path, workdir: str | Path | None = None) -> tuple[SystemStructure, list[str], float | None]:
    """Return (system, component order as in the file, DefaultExperiment stopTime)."""
    from kafsim.orchestrator.fmu_slave import FmuSlave
    path = Path(path)
    if not path.is_file():
        raise InputError("ssp", str(path), "an existing .ssp file")
    try:
        z = zipfile.ZipFile(path)
        root = ET.fromstring(z.read("SystemStructure.ssd"))
    except (zipfile.BadZipFile, KeyError, ET.ParseError) as exc:
        raise InputError("ssp", str(path), "an SSP 1.0 archive with SystemStructure.ssd", str(exc)) from None
    work = Path(workdir or tempfile.mkdtemp(prefix="kafsim-ssp-"))
    system = SystemStructure()
    order = []
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        name, source = comp.get("name"), comp.get("source")
        target = work / name / Path(source).name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(z.read(source))
        params = {}
        for p in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                               "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
            (val,) = list(p)
            kind = val.tag.split("}")[1]
            raw = val.get("value")
            params[p.get("name")] = (float(raw) if kind == "Real" else raw == "true" if kind == "Boolean" else int(raw))
        system.add_slave(FmuSlave(name, target), params)
        order.append(name)
    for c in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", NS):
        system.connect(f"{c.get('startElement')}.{c.get('startConnector')}",
                       f"{c.get('endElement')}.{c.get('endConnector')}")
    exp = root.find("ssd:DefaultExperiment", NS)
    stop = float(exp.get("stopTime")) if exp is not None and exp.get("stopTime") else None
    return system, order, stop
