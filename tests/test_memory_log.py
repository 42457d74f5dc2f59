"""Issue 26: the session's in-memory log (orchestrator.observers.MemoryLog) answers column queries
(the run summary's) without a second copy of every row, so a long session's peak memory is its
rows once, not twice."""

from __future__ import annotations

import tracemalloc

import numpy as np

from kafsim.orchestrator.observers import MemoryLog
from kafsim.orchestrator.recording.session import RECORD_COLUMNS


def _filled(blocks: int, rows: int = 50) -> tuple[MemoryLog, np.ndarray]:
    rng = np.random.default_rng(26)
    log, parts = MemoryLog(), []
    for b in range(blocks):
        r = rng.standard_normal((rows, len(RECORD_COLUMNS)))
        log(np.arange(b * rows, (b + 1) * rows, dtype=np.int64) * 1_000_000, r)
        parts.append(r)
    return log, np.concatenate(parts)


def test_columns_gathered_block_by_block_equal_the_rows():
    log, rows = _filled(40)
    for names in (["theta"], ["ref_theta", "ref_phi", "ref_alpha"], ["T_psi", "status", "cycle"]):
        idx = [RECORD_COLUMNS.index(n) for n in names]
        assert log.columns(names).tobytes() == np.ascontiguousarray(rows[:, idx]).tobytes()
    assert log.column("phi").tobytes() == np.ascontiguousarray(rows[:, RECORD_COLUMNS.index("phi")]).tobytes()
    assert log.data.tobytes() == rows.tobytes()                           # the whole, once asked for
    assert log.columns(["psi"]).tobytes() == np.ascontiguousarray(rows[:, [RECORD_COLUMNS.index("psi")]]).tobytes()


def test_summary_columns_do_not_copy_every_row():
    """What summarise() asks for (six angle columns, torques, ranges): the memory it allocates is
    a fraction of the rows held, not another copy of them (it was 1x before issue 26)."""
    log, rows = _filled(400)                        # 20 000 rows, 6 MB
    held = rows.nbytes
    del rows
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        ref = log.columns(["ref_theta", "ref_phi", "ref_alpha"])
        meas = log.columns(["theta", "phi", "alpha"])
        peaks = [float(np.abs(log.column(c)).max()) for c in ("torque_theta", "torque_phi", "torque_alpha", "T_psi")]
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert ref.shape == meas.shape == (20_000, 3) and len(peaks) == 4
    assert peak < 0.4 * held, f"{peak / 1e6:.1f} MB allocated for {held / 1e6:.1f} MB of rows"
