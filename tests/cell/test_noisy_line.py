"""End to end on a noisy serial line at the product's settings: 115200 baud, the demo's time scale.

At this line rate and time scale the MCU's queue is full for most of a cut, so frames that are
resent after corruption or loss meet a full queue: the host's window must follow the free slots
the MCU reports in every ACK and NAK, or the MCU latches ``buffer_overflow``.
"""

from __future__ import annotations

import json

from edge.cell.simulation import FaultSpec, Simulation, summarize
from edge.config import CellConfig, with_overrides

from .test_cell_e2e import check_journal_complete, executed


def test_one_percent_corruption_and_drops_at_line_speed(tmp_path):
    cfg = with_overrides(CellConfig(), simulate={"time_scale": 4.0, "mcu_baud": 115200})
    sim = Simulation(cfg, tmp_path / "sim", FaultSpec.parse("serial-corrupt=0.01,serial-drop=0.01"), seed=11)
    obs = sim.run(1)
    assert obs.stuck is None, f"{obs.stuck}; daemon log: {sim.daemon_log.read_text()[-3000:]}"
    s = summarize(sim, 1)
    assert (s["cycles_completed"], s["cycles_faulted"]) == (1, 0), s["faults"]
    assert [f["code"] for f in s["faults"]] == ["mcu_fault_reset"]   # the boot latch, nothing else
    # which the line reads as awaiting the first reset, never as a fault
    states = [name for _, name in obs.states]
    assert "awaiting_reset" in states and "fault" not in states, states
    assert s["segments_executed"] == s["segments_sent"] > 0 and s["segments_duplicated"] == 0
    assert s["segments_of_unjournalled_jobs"] == 0
    rows = check_journal_complete(sim)
    curves = json.loads(rows[0]["job_json"])["curves"]
    wanted = [(c["curve"], i) for c in curves for i in range(len(c["segments"]))]
    # every segment exactly once, in order
    assert [(r["curve"], r["segment"]) for r in executed(sim) if r["job_id"] == 1] == wanted
    assert "corrupted_bytes" in sim.mcu.stderr and "dropped_frames" in sim.mcu.stderr
