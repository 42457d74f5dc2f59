"""Build a :class:`~kafsim.orchestrator.system.SystemStructure` from an SSP 1.0 file (e.g. KafRig.ssp).

Components become :class:`~kafsim.orchestrator.fmu_slave.FmuSlave` s (FMI 2.0 FMUs) or
:class:`~kafsim.orchestrator.fmu3_slave.Fmu3Slave` s (FMI 3.0, e.g. KafRig3.ssp), chosen by the
``fmiVersion`` of each FMU's modelDescription.xml; connections plain connections, and each component's
inline ParameterSet its parameters. Only what KafRig.ssp uses is read: components with FMU sources,
connectors, connections, inline ParameterBindings (Real/Integer/Boolean). A connector or parameter whose
SSP type is not its FMU variable's (SSP 1.0 Real: FMI 2.0 Real, FMI 3.0 Float64; Integer: Integer, Int32)
or that names no variable of the FMU is refused with the component, variable and both types.
"""

from __future__ import annotations

import tempfile
import zipfile
import xml.etree.ElementTree as ET
from pathlib import Path

from kafsim.errors import InputError
from kafsim.orchestrator.system import SystemStructure

__all__ = ["load_ssp", "open_fmu", "fmi_version"]

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def fmi_version(fmu: str | Path) -> str:
    """The ``fmiVersion`` attribute of the FMU's modelDescription.xml (``"2.0"``, ``"3.0"``, ...)."""
    try:
        with zipfile.ZipFile(fmu) as z:
            return ET.fromstring(z.read("modelDescription.xml")).get("fmiVersion") or ""
    except (zipfile.BadZipFile, KeyError, ET.ParseError, OSError) as exc:
        raise InputError("fmu", str(fmu), "an FMU with a modelDescription.xml", str(exc)) from None


def open_fmu(name: str, fmu: str | Path):
    """The slave of an FMI 2.0 or FMI 3.0 Co-Simulation FMU, by its modelDescription's fmiVersion."""
    from kafsim.orchestrator.fmu3_slave import Fmu3Slave
    from kafsim.orchestrator.fmu_slave import FmuSlave
    version = fmi_version(fmu)
    if version.startswith("3."):
        return Fmu3Slave(name, fmu)
    if version == "2.0":
        return FmuSlave(name, fmu)
    raise InputError(f"{name}.fmu", str(fmu), "an FMI 2.0 or 3.0 Co-Simulation FMU", f"fmiVersion {version!r}")


def _check_type(comp: str, var: str, ssp_type: str, slave, table: dict, what: str) -> None:
    info = table.get(var)
    other = getattr(slave, "unsupported", {}).get(var)
    if info is None and other is not None:
        raise InputError(f"{comp}.{var}", ssp_type, "a Float64, Int32 or Boolean variable",
                         f"the FMU declares the {what} {other}, which kafsim's FMI 3.0 slave does not exchange")
    if info is None:
        raise InputError(f"{comp}.{var}", var, f"a variable of component {comp}'s FMU ({what})")
    if info.type != ssp_type:
        raise InputError(f"{comp}.{var}", ssp_type, f"{info.type}, the type of the FMU's variable",
                         f"the SSD declares the {what} {ssp_type}")


def load_ssp(path: str | Path, workdir: str | Path | None = None) -> tuple[SystemStructure, list[str], float | None]:
    """Return (system, component order as in the file, DefaultExperiment stopTime)."""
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
        slave = open_fmu(name, target)
        table = slave.variables()
        for conn in comp.iterfind("ssd:Connectors/ssd:Connector", NS):
            for typ in conn:
                _check_type(name, conn.get("name"), typ.tag.split("}")[1], slave, table, "connector")
        params = {}
        for p in comp.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                               "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
            (val,) = list(p)
            kind = val.tag.split("}")[1]
            _check_type(name, p.get("name"), kind, slave, table, "parameter")
            raw = val.get("value")
            params[p.get("name")] = (float(raw) if kind == "Real" else raw == "true" if kind == "Boolean" else int(raw))
        system.add_slave(slave, params)
        order.append(name)
    for c in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", NS):
        system.connect(f"{c.get('startElement')}.{c.get('startConnector')}",
                       f"{c.get('endElement')}.{c.get('endConnector')}")
    exp = root.find("ssd:DefaultExperiment", NS)
    stop = float(exp.get("stopTime")) if exp is not None and exp.get("stopTime") else None
    return system, order, stop
