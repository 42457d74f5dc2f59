"""The system structure: slaves, connections (with transforms), parameters -- checked as a whole
before the run (FMPy's validation style: every problem listed, not just the first).

A connection joins source variables (``slave.output``) to target variables (``slave.input``),
element by element, optionally through a :class:`~kafsim.orchestrator.transforms.Transform` that maps the
source vector to the target vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from kafsim.errors import InputError
from kafsim.orchestrator.slave import Slave

__all__ = ["Connection", "SystemStructure", "split_name"]


def split_name(qualified: str) -> tuple[str, str]:
    slave, _, var = qualified.partition(".")
    return slave, var


@dataclass
class Connection:
    sources: tuple[str, ...]
    targets: tuple[str, ...]
    transform: object | None = None
    name: str = ""

    def __post_init__(self):
        self.sources, self.targets = tuple(self.sources), tuple(self.targets)
        if not self.name:
            self.name = f"{self.sources[0]} -> {self.targets[0]}" + (" ..." if len(self.sources) > 1 else "")


@dataclass
class SystemStructure:
    slaves: dict[str, Slave] = field(default_factory=dict)
    connections: list[Connection] = field(default_factory=list)
    parameters: dict[str, dict] = field(default_factory=dict)

    def add_slave(self, slave: Slave, parameters: dict | None = None) -> None:
        self.slaves[slave.name] = slave
        self.parameters[slave.name] = dict(parameters or {})

    def connect(self, sources, targets, transform=None, name="") -> None:
        if isinstance(sources, str):
            sources, targets = (sources,), (targets,)
        self.connections.append(Connection(sources, targets, transform, name))

    def problems(self) -> list[str]:
        """Every problem of the structure, as readable sentences (empty list: fine)."""
        out = []
        tables = {n: s.variables() for n, s in self.slaves.items()}
        fed: dict[str, str] = {}
        for c in self.connections:
            if len(c.sources) != len(c.targets) and c.transform is None:
                out.append(f"connection {c.name}: {len(c.sources)} sources but {len(c.targets)} targets")
            types = []
            for role, names, want in (("source", c.sources, ("output",)), ("target", c.targets, ("input",))):
                ts = []
                for q in names:
                    slave, var = split_name(q)
                    if slave not in tables:
                        out.append(f"connection {c.name}: {role} {q}: no slave named {slave!r} "
                                   f"(slaves: {', '.join(sorted(tables))})")
                        ts.append(None)
                        continue
                    info = tables[slave].get(var)
                    if info is None:
                        out.append(f"connection {c.name}: {role} {q}: {slave} has no variable {var!r}")
                        ts.append(None)
                        continue
                    if info.causality not in want:
                        out.append(f"connection {c.name}: {role} {q} is a {info.causality}, not an {want[0]}")
                    ts.append(info.type)
                types.append(ts)
            src_t, tgt_t = types
            if c.transform is not None:
                tr = c.transform
                if len(tr.in_types) != len(c.sources) or len(tr.out_types) != len(c.targets):
                    out.append(f"connection {c.name}: transform {type(tr).__name__} maps {len(tr.in_types)} -> "
                               f"{len(tr.out_types)} values, the connection has {len(c.sources)} -> {len(c.targets)}")
                else:
                    for q, t, want in zip(c.sources, src_t, tr.in_types):
                        if t and t != want:
                            out.append(f"connection {c.name}: {q} is {t}, transform {type(tr).__name__} takes {want}")
                    for q, t, want in zip(c.targets, tgt_t, tr.out_types):
                        if t and t != want:
                            out.append(f"connection {c.name}: {q} is {t}, transform {type(tr).__name__} gives {want}")
            else:
                for qs, ts, qt, tt in zip(c.sources, src_t, c.targets, tgt_t):
                    if ts and tt and ts != tt:
                        out.append(f"connection {c.name}: {qs} is {ts} but {qt} is {tt} (add a transform)")
            for q in c.targets:
                if q in fed:
                    out.append(f"input {q} is fed by two connections: {fed[q]} and {c.name}")
                fed[q] = c.name
        for slave, params in self.parameters.items():
            table = tables.get(slave, {})
            for key in params:
                info = table.get(key)
                if info is None or info.causality not in ("parameter", "input"):
                    out.append(f"parameter {slave}.{key}: {slave} has no such parameter")
        return out

    def check(self) -> None:
        """Raise :class:`InputError` listing every problem."""
        probs = self.problems()
        if probs:
            raise InputError("system", f"{len(probs)} problem(s)", "a consistent system structure",
                             "; ".join(probs))
