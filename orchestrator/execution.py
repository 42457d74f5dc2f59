"""The execution: owns simulation time, the algorithm, observers and manipulators.

Time is an integer count of nanoseconds, t_k = t0 + k * dt (never summed). The step loop::

    for k in range(n):
        t = t0 + k * dt
        for m in manipulators: m.step_commencing(t, self)
        algorithm.do_step(t, dt)
        for o in observers: o.step_complete(t, self)    # the record of tick t_k

An observer's record of tick t_k holds the plant as the controller sampled it at t_k
(``algorithm.before``) and what the controller computed from it (``algorithm.outputs``).
Observers only read; events go through :meth:`Execution.log`; a session ends when an observer or
manipulator calls :meth:`request_stop` or after ``n`` steps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

__all__ = ["Observer", "Manipulator", "Event", "RunResult", "Execution", "LEVELS"]

LEVELS = ("DEBUG", "INFO", "WARN", "ERROR", "FATAL")


@dataclass(frozen=True)
class Event:
    t_ns: int
    level: str
    text: str

    def as_dict(self):
        return {"t": self.t_ns * 1e-9, "level": self.level, "text": self.text}


class Observer:
    """Sees every step, read-only. Override what you need."""

    def setup(self, execution) -> None: ...
    def step_complete(self, t_ns: int, execution) -> None: ...
    def event(self, ev: Event) -> None: ...
    def finish(self, execution, error: BaseException | None) -> None: ...


class Manipulator:
    """Acts before each step, through modifiers on named variables (faults)."""

    def setup(self, execution) -> None: ...
    def step_commencing(self, t_ns: int, execution) -> None: ...


@dataclass
class RunResult:
    steps: int
    t_end_ns: int
    wall_s: float
    stop_reason: str
    error: BaseException | None = None


class Execution:
    def __init__(self, algorithm, tick_ns: int, start_ns: int = 0):
        if not isinstance(tick_ns, int) or tick_ns <= 0:
            raise ValueError("tick_ns must be a positive integer")
        self.algorithm = algorithm
        self.tick_ns = tick_ns
        self.start_ns = start_ns
        self.observers: list[Observer] = []
        self.manipulators: list[Manipulator] = []
        self.events: list[Event] = []
        self._stop_at: int | None = None
        self.stop_reason = ""
        self.t_ns = start_ns

    def add_observer(self, o: Observer) -> None:
        self.observers.append(o)

    def add_manipulator(self, m: Manipulator) -> None:
        self.manipulators.append(m)

    def log(self, t_ns: int, level: str, text: str) -> None:
        ev = Event(t_ns, level, text)
        self.events.append(ev)
        for o in self.observers:
            o.event(ev)

    def request_stop(self, t_ns: int, reason: str) -> None:
        """End the run after the step of time ``t_ns`` (the earliest request wins)."""
        if self._stop_at is None or t_ns < self._stop_at:
            self._stop_at = t_ns
            self.stop_reason = reason

    def run(self, n_steps: int) -> RunResult:
        alg, t0, dt = self.algorithm, self.start_ns, self.tick_ns
        wall0 = time.perf_counter()
        k = 0
        error = None
        try:
            alg.setup(t0)
            for o in self.observers:
                o.setup(self)
            for m in self.manipulators:
                m.setup(self)
            manips, observers = self.manipulators, self.observers
            for k in range(n_steps):
                t = t0 + k * dt
                self.t_ns = t
                for m in manips:
                    m.step_commencing(t, self)
                alg.do_step(t, dt)
                for o in observers:
                    o.step_complete(t, self)
                if self._stop_at is not None and t >= self._stop_at:
                    break
            else:
                k = n_steps - 1
                self.stop_reason = self.stop_reason or "duration reached"
        except BaseException as exc:   # noqa: BLE001 - recorded, then re-raised by the caller
            error = exc
            self.log(self.t_ns, "ERROR", f"run aborted at t = {self.t_ns * 1e-9:.3f} s: {exc}")
        finally:
            alg.terminate()
            for o in self.observers:
                try:
                    o.finish(self, error)
                except Exception:
                    if error is None:
                        raise
        steps = k + 1 if error is None else k
        return RunResult(steps, t0 + steps * dt, time.perf_counter() - wall0, self.stop_reason or "error", error)
