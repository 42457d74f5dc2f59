"""Issue 4: the co-simulation algorithm with mock slaves (no FMU needed)."""

from __future__ import annotations

import pytest

from kafsim.orchestrator.algorithm import FixedStepAlgorithm
from kafsim.errors import InputError
from kafsim.orchestrator.execution import Execution, Observer
from kafsim.orchestrator.manipulators import Fault, FaultInjector
from kafsim.orchestrator.slave import FunctionSlave
from kafsim.orchestrator.system import SystemStructure
from kafsim.orchestrator.transforms import Transform


def loop_system():
    """plant: y = number of completed steps' sum of u; controller: u = y + 1000 (records what it saw)."""
    def plant(t, dt, inp, st):
        st["x"] = st.get("x", 0) + inp["u"]
        return {"y": st["x"]}

    def ctrl(t, dt, inp, st):
        st.setdefault("seen", []).append((t, inp["y"]))
        return {"u": inp["y"] + 1}
    p = FunctionSlave("plant", {"u": "Integer"}, {"y": "Integer"}, plant)
    c = FunctionSlave("controller", {"y": "Integer"}, {"u": "Integer"}, ctrl)
    s = SystemStructure()
    s.add_slave(p)
    s.add_slave(c)
    s.connect("plant.y", "controller.y")
    s.connect("controller.u", "plant.u")
    return s, p, c


def test_firmware_order_controller_sees_y_k_and_its_u_k_drives_the_same_step():
    s, p, c = loop_system()
    ex = Execution(FixedStepAlgorithm(s, "firmware", ["controller", "plant"]), 1_000_000)
    ex.run(4)
    # x_{k+1} = x_k + (x_k + 1): 0 -> 1 -> 3 -> 7 -> 15; the controller saw x_k at t_k
    assert c.state["seen"] == [(0, 0), (1_000_000, 1), (2_000_000, 3), (3_000_000, 7)]
    assert p.state["x"] == 15


def test_jacobi_order_delays_by_one_step():
    s, p, c = loop_system()
    ex = Execution(FixedStepAlgorithm(s, "jacobi", ["controller", "plant"]), 1_000_000)
    ex.run(4)
    # u reaches the plant one step late: plant adds u_{k-1}
    assert [y for _, y in c.state["seen"]] == [0, 0, 1, 2]
    assert p.state["x"] == 0 + 1 + 1 + 2     # the plant adds u_{k-1}: 0, 1, 1, 2


def test_time_grid_is_integer_and_drift_free_over_a_million_steps():
    class Times(Observer):
        def __init__(self):
            self.n, self.last, self.bad = 0, None, 0

        def step_complete(self, t_ns, execution):
            if t_ns != 7 + self.n * 333_333:
                self.bad += 1
            self.n += 1
            self.last = t_ns
    s = SystemStructure()
    s.add_slave(FunctionSlave("a", {}, {}, lambda t, dt, i, st: {}))
    obs = Times()
    ex = Execution(FixedStepAlgorithm(s, "firmware"), 333_333, start_ns=7)
    ex.add_observer(obs)
    res = ex.run(1_000_000)
    assert obs.bad == 0 and obs.n == 1_000_000
    assert obs.last == 7 + 999_999 * 333_333 and isinstance(obs.last, int)
    assert res.t_end_ns == 7 + 1_000_000 * 333_333
    # the float sum the grid avoids would have drifted
    t = 7e-9
    for _ in range(1_000_000):
        t += 333_333e-9
    assert abs(t - res.t_end_ns * 1e-9) > 1e-9


class Double(Transform):
    in_types, out_types = ("Integer",), ("Real",)

    def apply(self, values):
        return [2.0 * values[0]]


def test_connection_checks_list_every_problem():
    a = FunctionSlave("a", {"i": "Integer"}, {"o": "Integer", "r": "Real"}, lambda *x: {})
    b = FunctionSlave("b", {"x": "Real", "n": "Integer"}, {"z": "Real"}, lambda *x: {})
    s = SystemStructure()
    s.add_slave(a)
    s.add_slave(b, {"nope": 1})
    s.connect("a.o", "b.x")            # Integer -> Real without a transform
    s.connect("a.r", "b.n")            # Real -> Integer
    s.connect("b.z", "a.o")            # target is an output
    s.connect("c.q", "b.x")            # no slave c; and b.x fed twice
    s.connect("a.missing", "b.n")      # unknown variable; b.n fed twice
    s.connect(["a.o", "a.o"], ["b.x"], Double())   # transform arity
    probs = s.problems()
    text = "\n".join(probs)
    assert "a.o is Integer but b.x is Real" in text
    assert "a.r is Real but b.n is Integer" in text
    assert "target a.o is a output, not an input" in text
    assert "no slave named 'c'" in text
    assert "b.x is fed by two connections" in text and "b.n is fed by two connections" in text
    assert "a has no variable 'missing'" in text
    assert "transform Double maps 1 -> 1 values" in text
    assert "parameter b.nope" in text
    with pytest.raises(InputError, match="problem"):
        FixedStepAlgorithm(s)


def test_transform_on_a_connection_and_a_clean_system_passes():
    a = FunctionSlave("a", {}, {"o": "Integer"}, lambda t, dt, i, st: {"o": t // 1000})
    seen = []
    b = FunctionSlave("b", {"x": "Real"}, {}, lambda t, dt, i, st: seen.append(i["x"]) or {})
    s = SystemStructure()
    s.add_slave(a)
    s.add_slave(b)
    s.connect(["a.o"], ["b.x"], Double())
    assert s.problems() == []
    Execution(FixedStepAlgorithm(s, "firmware", ["a", "b"]), 1000).run(3)
    assert seen == [0.0, 2.0, 4.0]


def test_fault_injector_installs_and_clears_modifiers_at_their_ticks(monkeypatch):
    s, p, c = loop_system()
    ex = Execution(FixedStepAlgorithm(s, "firmware", ["controller", "plant"]), 1_000_000)
    ex.add_manipulator(FaultInjector([Fault("encoder_jump", 0.002, "y", until_s=0.004, counts=100)],
                                     controller="controller"))
    # the generic fault targets controller.encoder_count_<joint>; point it at our mock input
    monkeypatch.setattr(Fault, "target", lambda self, plant="plant", controller="controller": "controller.y")
    ex.run(6)
    seen = [y for _, y in c.state["seen"]]
    x = [0]
    for k in range(6):                      # replay: +100 on what the controller sees in [2 ms, 4 ms)
        y = x[-1] + (100 if 2 <= k < 4 else 0)
        x.append(x[-1] + y + 1)
    assert seen == [x[k] + (100 if 2 <= k < 4 else 0) for k in range(6)]
    assert [e.text for e in ex.events] == ["fault injected: y encoder jumps by 100 counts",
                                          "fault cleared: y encoder jumps by 100 counts"]
    assert [e.t_ns for e in ex.events] == [2_000_000, 4_000_000]


def test_a_failing_slave_stops_the_run_records_the_error_and_terminates_all():
    from kafsim.orchestrator.slave import SlaveError

    def boom(t, dt, i, st):
        if t >= 3000:
            raise SlaveError("b: link lost")
        return {}
    a = FunctionSlave("a", {}, {}, lambda *x: {})
    b = FunctionSlave("b", {}, {}, boom)
    s = SystemStructure()
    s.add_slave(a)
    s.add_slave(b)
    ex = Execution(FixedStepAlgorithm(s), 1000)
    res = ex.run(10)
    assert isinstance(res.error, SlaveError) and res.steps == 3
    assert ex.events[-1].level == "ERROR" and "link lost" in ex.events[-1].text
    assert a.calls[-1][0] == "terminate" and b.calls[-1][0] == "terminate"


class Blocks(Observer):
    def setup(self, ex):
        self.blocks = []

    def steps_complete(self, t_ns, dt_ns, trace, ex):
        self.blocks.append((t_ns, len(trace)))


def test_blocks_respect_the_longest_block_and_the_manipulators_next_action():
    from kafsim.orchestrator.execution import Manipulator

    class At(Manipulator):
        def __init__(self, times):
            self.times, self.calls = times, []

        def step_commencing(self, t_ns, ex):
            self.calls.append(t_ns)

        def next_action_ns(self, t_ns):
            later = [t for t in self.times if t > t_ns]
            return later[0] if later else t_ns
    s, p, c = loop_system()
    ex = Execution(FixedStepAlgorithm(s, "firmware", ["controller", "plant"]), 1_000_000)
    ex.max_block_ns = 10_000_000
    obs, man = Blocks(), At([3_500_000, 25_000_000])
    ex.add_observer(obs)
    ex.add_manipulator(man)
    res = ex.run(40)
    assert res.steps == 40
    # 3.5 ms falls between ticks: the block before it ends at 3 ms, the next starts at 4 ms
    assert obs.blocks == [(0, 4), (4_000_000, 10), (14_000_000, 10), (24_000_000, 1), (25_000_000, 10),
                          (35_000_000, 5)]
    assert man.calls == [t for t, _ in obs.blocks]
    # blocks change nothing about the result: the same as one-step blocks
    s2, p2, c2 = loop_system()
    Execution(FixedStepAlgorithm(s2, "firmware", ["controller", "plant"]), 1_000_000).run(40)
    assert c.state["seen"] == c2.state["seen"] and p.state["x"] == p2.state["x"]


def test_a_stop_request_ends_the_block_at_the_requested_tick():
    class StopAt(Observer):
        def steps_complete(self, t_ns, dt_ns, trace, ex):
            ex.request_stop(7_000_000, "enough")
    s, p, c = loop_system()
    ex = Execution(FixedStepAlgorithm(s, "firmware", ["controller", "plant"]), 1_000_000)
    ex.max_block_ns = 5_000_000
    obs = Blocks()
    ex.add_observer(StopAt())
    ex.add_observer(obs)
    res = ex.run(100)
    assert res.steps == 8 and res.stop_reason == "enough" and res.t_end_ns == 8_000_000
    assert obs.blocks == [(0, 5), (5_000_000, 3)]


def test_a_per_step_observer_gets_one_step_blocks():
    class Old(Observer):
        def setup(self, ex):
            self.t = []

        def step_complete(self, t_ns, ex):
            self.t.append(t_ns)
    s, p, c = loop_system()
    ex = Execution(FixedStepAlgorithm(s, "firmware", ["controller", "plant"]), 1_000_000)
    old, obs = Old(), Blocks()
    ex.add_observer(old)
    ex.add_observer(obs)
    ex.run(7)
    assert old.t == [k * 1_000_000 for k in range(7)]
    assert obs.blocks == [(k * 1_000_000, 1) for k in range(7)]
