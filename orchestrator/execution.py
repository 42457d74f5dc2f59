"""The execution: owns simulation time, the algorithm, observers and manipulators.

Time is an integer count of nanoseconds, t_k = t0 + k * dt (never summed). The step loop runs
blocks of steps::

    while k < n:
        t = t0 + k * dt
        for m in manipulators: m.step_commencing(t, self)
        trace = algorithm.do_steps(t, dt, self.block_length(t, n - k))
        for o in observers: o.steps_complete(t, dt, trace, self)    # the records of t_k, t_k+1, ...
        k += len(trace)

A block never spans a manipulator's next action (:meth:`Manipulator.next_action_ns`), a requested
stop, or more than :attr:`Execution.max_block_ns` of simulated time, and it ends after a step
that changed a watched output. An observer that implements only the per-step
:meth:`Observer.step_complete` gets one-step blocks (and may read ``algorithm.before`` /
``algorithm.outputs``: the plant as the controller sampled it at t_k, and what the controller
computed from it). Observers only read; events go through :meth:`Execution.log`; a session ends
when an observer or manipulator calls :meth:`request_stop` or after ``n`` steps.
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
    """Sees every step, read-only. Override what you need: :meth:`steps_complete` (a block of steps
    as trace rows, see ``FixedStepAlgorithm.trace_index``) or :meth:`step_complete` (one step; the
    execution then runs one-step blocks)."""

    def setup(self, execution) -> None: ...
    def step_complete(self, t_ns: int, execution) -> None: ...

    def steps_complete(self, t_ns: int, dt_ns: int, trace, execution) -> None:
        """Steps at ``t_ns + i * dt_ns`` for the rows ``i`` of ``trace`` (a view: copy what you keep)."""
        self.step_complete(t_ns, execution)

    def event(self, ev: Event) -> None: ...
    def finish(self, execution, error: BaseException | None) -> None: ...

    @classmethod
    def per_step(cls) -> bool:
        """True if this observer needs one-step blocks (it implements only :meth:`step_complete`)."""
        return cls.step_complete is not Observer.step_complete and cls.steps_complete is Observer.steps_complete


class Manipulator:
    """Acts before each block of steps, through modifiers on named variables (faults)."""

    def setup(self, execution) -> None: ...
    def step_commencing(self, t_ns: int, execution) -> None: ...

    def next_action_ns(self, t_ns: int) -> int | None:
        """The next time after ``t_ns`` at which :meth:`step_commencing` must run (a block ends
        before it); a time <= ``t_ns``: nothing left to do; None: at every step."""
        return None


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
        #: longest block of steps, ns of simulated time (observers lag the simulation by at most this)
        self.max_block_ns = 50_000_000
        self._one_step = False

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

    def block_length(self, t_ns: int, remaining: int) -> int:
        """Steps in the block starting at ``t_ns`` (at most ``remaining``)."""
        dt = self.tick_ns
        if self._one_step:
            return 1
        n = min(remaining, max(1, self.max_block_ns // dt))
        for m in self.manipulators:
            nxt = m.next_action_ns(t_ns)
            if nxt is None:
                return 1
            if nxt > t_ns:
                n = min(n, -(-(nxt - t_ns) // dt))       # the steps before nxt
        if self._stop_at is not None:
            n = min(n, max(0, -(-(self._stop_at - t_ns) // dt)) + 1)   # up to the first step >= stop
        return max(1, n)

    def run(self, n_steps: int) -> RunResult:
        alg, t0, dt = self.algorithm, self.start_ns, self.tick_ns
        wall0 = time.perf_counter()
        done = 0
        error = None
        try:
            alg.setup(t0)
            for o in self.observers:
                o.setup(self)
            for m in self.manipulators:
                m.setup(self)
            manips, observers = self.manipulators, self.observers
            self._one_step = any(o.per_step() for o in observers)
            while done < n_steps:
                t = t0 + done * dt
                self.t_ns = t
                for m in manips:
                    m.step_commencing(t, self)
                trace = alg.do_steps(t, dt, self.block_length(t, n_steps - done))
                got = len(trace)
                if got:
                    self.t_ns = t + (got - 1) * dt
                    for o in observers:
                        o.steps_complete(t, dt, trace, self)
                done += got
                if alg.failure is not None:
                    self.t_ns = t + got * dt
                    raise alg.failure
                if self._stop_at is not None and self.t_ns >= self._stop_at:
                    break
            else:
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
        return RunResult(done, t0 + done * dt, time.perf_counter() - wall0, self.stop_reason or "error", error)
