"""A campaign across the process boundary: ``sim serve`` in one process, ``campaign run --bench`` in another.

The rehearsal procedure (``procedures/rehearsal.toml``: the paper's six runs, swept at 20 oct/min over
3–25 Hz, ~11 s each) runs in real time over the python-can-remote bridge, with its progress on a
pseudo-terminal as an operator sees it, and is compared with the same procedure on the in-process
simulation (virtual clock, nominal unit).  Several sessions one after the other on one served bench:
each opens its own connection, rebases the interface timestamps into its own bench time and
keeps the devices' watchdog fed.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hil_processes import Served, isobench, run_on_terminal

from bench.recording import read_recording
from bench.recording.analysis import clock_maps
from bench.sim.bridge import LocalBridge
from drivers.can.protocol import Codec
from ident.kinematics.frames import G0
from procedures.campaign_results import read_analysis
from procedures.test_record import read_record, sha256_file

ROOT = Path(__file__).resolve().parent.parent
SIM_BENCH = ROOT / "procedures" / "benches" / "sim.toml"
REHEARSAL = ROOT / "procedures" / "rehearsal.toml"
#: Natural frequencies of the served campaign against the in-process one (relative).  Natural, not damped:
#: Rz's ζ ≈ 0.85 makes f_d = f_n √(1 − ζ²) move by ζ²/(1 − ζ²) ≈ 2.6 times any relative change of ζ.
MODE_TOLERANCE = 0.005
#: Damping ratios, served against in process (relative).
DAMPING_TOLERANCE = 0.02
#: ``sweep Tx: …| 3.5/10.2 s [00:01<00:02, 6.01 Hz, 0.291 g]`` → run, frequency, level, unit
POSTFIX = re.compile(r"sweep (\w\w):[^\r\n\[]*\[[^\]]*?, (\d+\.\d+) Hz, ([-\d.e+]+) (g|deg)\]")

pytestmark = pytest.mark.slow


#: Heartbeat periods the host's supervisor waits before it ramps the drives down, over the bridge.  Between
#: Python processes on one computer busy with other jobs the served devices fall up to ~150 ms behind
#: (their own heartbeat timestamps show the gaps) and a stream frame takes up to ~110 ms through the relay
#: (`bench.sim.bridge`, measured at load 10 on 2 cores); 3 periods (150 ms, the simulated bench's) leave
#: no margin for a 70 s campaign, 6 (300 ms) do and stay below the devices' 0.5 s host watchdog.
BRIDGE_LOSS_PERIODS = 6


@pytest.fixture
def bench_file(bridge: LocalBridge, tmp_path: Path) -> Path:
    path = bridge.bench_file(SIM_BENCH, tmp_path / "bench.toml")
    text = path.read_text(encoding="utf-8")
    assert "heartbeat_loss_periods = 3 " in text
    path.write_text(text.replace("heartbeat_loss_periods = 3 ", f"heartbeat_loss_periods = {BRIDGE_LOSS_PERIODS} "),
                    encoding="utf-8")
    return path


@pytest.fixture
def served(bench_file: Path, tmp_path: Path, hardware_bench: Path | None) -> Iterator[Served]:
    if hardware_bench is not None:
        pytest.skip("compares with the in-process simulation: not on real hardware")
    s = Served(bench_file, tmp_path / "summary.json", "--seed", "1")
    try:
        yield s
    finally:
        s.kill()


def _progress(terminal: str) -> dict[str, list[tuple[float, float, str]]]:
    """Run → (drive frequency Hz, level, unit) of every progress bar drawn."""
    out: dict[str, list[tuple[float, float, str]]] = {}
    for run, f, level, unit in POSTFIX.findall(terminal):
        out.setdefault(run, []).append((float(f), float(level), unit))
    return out


def _check_progress(terminal: str, where: str) -> None:
    """Every run's bar shows the drive frequency sweeping up and the level the drive measures."""
    seen = _progress(terminal)
    assert sorted(seen) == ["Rx", "Ry", "Rz", "Tx", "Ty", "Tz"], (where, sorted(seen), terminal[-2000:])
    for run, points in seen.items():
        running = [(f, lv, u) for f, lv, u in points if 3.2 < f < 24.0]
        assert len(running) >= 5, (where, run, points)
        freqs = [f for f, _, _ in running]
        assert freqs == sorted(freqs) and freqs[-1] > 2 * freqs[0], (where, run, freqs)
        for f, level, unit in running:
            if run.startswith("T"):   # 2 mm peak at f: the acceleration amplitude the controller measures
                assert unit == "g" and level == pytest.approx((2 * math.pi * f) ** 2 * 2e-3 / G0, rel=0.02), \
                    (where, run, f, level)
            else:
                assert unit == "deg" and level == pytest.approx(0.5, rel=0.01), (where, run, f, level)


def _check_recordings(directory: Path, simulated: bool) -> None:
    """The campaign record and its recordings: complete, hashed, readable, in bench time."""
    state = json.loads((directory / "campaign.json").read_text(encoding="utf-8"))
    assert state["status"] == "complete" and state["interruptions"] == 0 and not state.get("partials"), state
    assert state["settings"]["simulate"] is simulated
    record = read_record(directory / "record.json")
    assert [r.run for r in record.recordings] == ["Tx", "Ty", "Tz", "Rx", "Ry", "Rz"]
    assert record.interruptions == 0 and not record.partials
    assert (directory / "report.html").stat().st_size > 50_000
    codec = Codec()
    device_ids = {codec.frame_id(n) for n in ("SHAKER_STATUS", "STAGE_STATUS", "SHAKER_HEARTBEAT")}
    for ref in record.recordings:
        path = directory / ref.path
        assert sha256_file(path) == ref.sha256
        rec = read_recording(path)
        ext = rec.summary.extent
        assert ext.footer and not rec.truncated and ext.lost_bytes == 0 and not ext.damage, path
        assert rec.summary.metadata["isobench"]["simulated"] == ("true" if simulated else "false")
        session = rec.summary.metadata["isobench.session"]
        assert json.loads(session["aborted"]) is False and not session["insufficient"], session
        kinds = [e.kind for e in rec.events]
        assert kinds[0] == "session-start" and kinds[-1] == "session-end" and "excitation-done" in kinds, kinds
        assert all(s.lost == 0 and s.counter.size > 8000 for s in rec.sensors.values()), path
        # bench time: seconds from this session's start, the devices' frames (timestamped on their own
        # clock, since the served process started) rebased onto it; samples and frames agree
        duration = float(session["bench_duration_s"])
        stamps = np.array([m.timestamp for m in rec.raw_frames() if m.arbitration_id in device_ids])
        assert stamps.size > 500 and 0.0 <= stamps.min() < 5.0 and stamps.max() <= duration + 1e-6, path
        assert np.all(np.diff(stamps[np.argsort(stamps, kind="stable")]) < 0.5)
        # samples carry their node's clock (a served node's runs from when `sim serve` started, as a real
        # node's from its power-up); mapped onto bench time they lie in the session
        maps = clock_maps(rec)
        assert set(maps.synchronised) == set(rec.sensors) | {"shaker", "stage"}, maps.synchronised
        for name, s in rec.sensors.items():
            a, b = maps.sensors[name]
            assert 0.0 <= a + b * float(s.time_s[0]) and a + b * float(s.time_s[-1]) <= duration + 0.1, name


def test_served_campaign_is_complete_and_agrees_with_the_in_process_one(served: Served, bench_file: Path,
                                                                      tmp_path: Path) -> None:
    ref_dir, hil_dir = tmp_path / "in-process", tmp_path / "served"
    code_ref, out_ref, term_ref = run_on_terminal(
        isobench("campaign", "run", REHEARSAL, "--sim", "--leg-spread", "0", "--seed", "1", "-o", ref_dir),
        timeout_s=600)
    assert code_ref in (0, 1), out_ref + term_ref[-3000:]
    code, out, term = run_on_terminal(isobench("campaign", "run", REHEARSAL, "--bench", bench_file, "-o", hil_dir),
                                      timeout_s=600)
    assert served.stop() == 0, served.stderr
    assert code == code_ref, out + term[-3000:]
    _check_recordings(ref_dir, simulated=True)
    _check_recordings(hil_dir, simulated=False)
    ref, hil = read_record(ref_dir / "record.json"), read_record(hil_dir / "record.json")
    assert hil.verdict == ref.verdict and hil.bench == str(bench_file.resolve())
    assert [m.name for m in hil.failed()] == [m.name for m in ref.failed()]
    a_ref, a_hil = read_analysis(ref_dir / "analysis.json"), read_analysis(hil_dir / "analysis.json")
    rows = []
    natural = {}
    for m_ref, m_hil in zip(a_ref.modes, a_hil.modes, strict=True):
        assert m_ref.dof == m_hil.dof
        fn_ref, fn_hil = (m.measured_hz / math.sqrt(1 - m.measured_damping**2) for m in (m_ref, m_hil))
        natural[m_ref.dof] = (fn_ref, fn_hil)
        rows.append(f"{m_ref.dof} f_d {m_hil.measured_hz:.4f}/{m_ref.measured_hz:.4f} Hz, f_n {fn_hil:.4f}/"
                    f"{fn_ref:.4f} Hz ({100 * (fn_hil / fn_ref - 1):+.3f} %), ζ {m_hil.measured_damping:.4f}/"
                    f"{m_ref.measured_damping:.4f}")
    print("[hil] campaign", hil.verdict, "served/in-process:", "; ".join(rows))
    for m_ref, m_hil in zip(a_ref.modes, a_hil.modes, strict=True):
        fn_ref, fn_hil = natural[m_ref.dof]
        assert fn_hil == pytest.approx(fn_ref, rel=MODE_TOLERANCE), rows
        assert m_hil.measured_damping == pytest.approx(m_ref.measured_damping, rel=DAMPING_TOLERANCE), rows
    # the devices saw one host session per run, and nothing of the host's went missing for the watchdog
    summary = served.summary()
    assert not any("HOST_HEARTBEAT_LOST" in a for d in summary["drives"].values() for a in d["alarms"])
    assert summary["frames_sent"]["SHAKER_ACK"] > 0 and summary["frames_sent"]["STAGE_ACK"] > 0
    # progress on the terminal: drive frequency and measured level, in process and over the bridge
    _check_progress(term_ref, "in process")
    _check_progress(term, "served")
