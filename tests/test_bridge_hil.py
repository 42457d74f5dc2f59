"""Against a real controller board (Arduino Due with the kafsim firmware): skipped unless the
environment variable KAFSIM_HIL_PORT names its serial port (e.g. /dev/ttyACM0, the native USB
port). See docs/hil.md. The motor drivers must be unpowered: the board drives its PWM pins."""

from __future__ import annotations

import os

import numpy as np
import pytest

from kafsim.hw_bridge import protocol as P
from kafsim.fmus.controller.core_binding import STATUS, ControllerCore
from kafsim.hw_bridge.serial_slave import INPUTS, OUTPUTS, SerialControllerSlave, query_hello
from kafsim.hw_bridge.testing import DcMotorPlant

PORT = os.environ.get("KAFSIM_HIL_PORT")
pytestmark = [pytest.mark.hardware,
              pytest.mark.skipif(not PORT, reason="needs a real board: set KAFSIM_HIL_PORT")]
SHORT = {"n_cycles": 2, "ramp_time": 0.3, "dwell_time": 0.05, "rom_scale_start": 0.2}
DT = 1_000_000


def test_board_says_hello_with_our_layout_hash():
    h = query_hello(PORT)
    assert h.name == "kafsim-due"
    assert h.layout_hash == P.layout_hash(), "flash the firmware built from this tree (docs/hil.md)"


@pytest.mark.parametrize("paced", [False, True])
def test_short_session_on_the_board_matches_the_core(paced):
    """The Due's soft-float double arithmetic must give the host's results bit for bit."""
    s = SerialControllerSlave("controller", PORT, paced=paced)
    s.setup(0, SHORT)
    s.bind([n for n, _ in INPUTS], [n for n, _ in OUTPUTS])
    core, plant = ControllerCore(SHORT), DcMotorPlant(SHORT)
    try:
        for k in range(1650):
            counts, codes = plant.sensors()
            s.set_inputs(counts + codes)
            s.step(k * DT, DT)
            got = s.get_outputs()
            out = core.step(counts, codes)
            assert tuple(got[:3]) == tuple(out["pwm"]), k
            assert np.array(got[3:10], np.float32).tobytes() == \
                np.array(out["ref"] + out["torque_est"], np.float32).tobytes(), k
            assert tuple(got[10:]) == (out["status"], out["phase"], out["cycle"]), k
            plant.advance(got[:3], 1e-3)
    finally:
        s.terminate()
    assert got[10] == STATUS["FINISHED"]
    assert s.board_stats.steps == 1650
    print(f"\nboard, paced={paced}: {s.retried_frames} retried, {s.bad_frames} bad frames, "
          f"{s.missed_deadlines} missed deadlines, {s.board_stats}")
