"""Damaged MCAP recordings (issue 12): every intact chunk is read around a damaged one, the lost time
ranges are reported, the data-quality verdict says what was lost, and no damage ends in a traceback or a
confident answer from data the verdict calls insufficient."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.opcode import Opcode
from test_contracts import LOST_RANGE_KEYS

from bench.recording import read_recording
from bench.recording.quality import MAX_LOST_TIME_FRACTION
from ident.model.isolator_file import IsolatorSpec
from procedures.cli import main

_HEAD = struct.Struct("<BQ")


def _top_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, total length) of every top-level record of an intact MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = _HEAD.unpack_from(data, pos)
        out.append((pos, op, 9 + length))
        if op == Opcode.FOOTER:
            break
        pos += 9 + length
    return out


def _chunks(data: bytes) -> list[tuple[int, int, int, int]]:
    """(offset, length, start ns, end ns) of every chunk."""
    out = []
    for p, op, n in _top_records(data):
        if op == Opcode.CHUNK:
            start_ns, end_ns = struct.unpack_from("<QQ", data, p + 9)
            out.append((p, n, int(start_ns), int(end_ns)))
    return out


@pytest.fixture(scope="session")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """One short fast simulated sweep (4–12 Hz at 10 oct/min, about 10 s of bench time, 20 chunks)."""
    path = tmp_path_factory.mktemp("small") / "run.mcap"
    assert main(["bench", "sweep", "--axis", "Tz", "--from", "4", "--to", "12", "--rate", "10", "--amplitude",
                 "0.2g", "--sim", "--quiet", "-o", str(path)]) == 0
    return path.read_bytes()


def _write(tmp_path: Path, data: bytes | bytearray, name: str = "damaged.mcap") -> Path:
    p = tmp_path / name
    p.write_bytes(bytes(data))
    return p


def _messages(path: Path) -> dict[str, list[float]]:
    rec = read_recording(path)
    return {n: s.time_s.tolist() for n, s in rec.sensors.items()}


def test_one_corrupt_chunk_costs_only_its_time_range(small_run: bytes, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    chunks = _chunks(small_run)
    assert len(chunks) >= 6
    off, length, t0, t1 = chunks[len(chunks) // 2]
    data = bytearray(small_run)
    data[off + length // 2] ^= 0x01  # one bit, inside the compressed data
    bad = _write(tmp_path, data)
    intact = read_recording(_write(tmp_path, small_run, "intact.mcap"))
    rec = read_recording(bad)
    q = rec.quality
    assert q.verdict == "degraded" and q.corrupt_chunks == 1 and not rec.truncated
    (d,) = q.damage
    assert d.what == "chunk" and d.offset == off and d.length == length and d.range_from == "chunk index"
    assert (d.start_s, d.end_s) == (t0 * 1e-9, t1 * 1e-9)
    assert rec.summary.extent.chunks == len(chunks) - 1
    # every sample outside the lost range is read, none inside it
    for name, s in intact.sensors.items():
        kept = rec.sensors[name].counter
        missing = np.setdiff1d(s.counter, kept)
        assert np.isin(kept, s.counter).all() and missing.size > 0
        assert missing.size == missing[-1] - missing[0] + 1  # one contiguous stretch: the lost chunk's blocks
        assert missing.size < 0.1 * s.counter.size
        i = np.searchsorted(s.counter, kept)
        assert s.accel is not None
        np.testing.assert_array_equal(rec.sensors[name].accel, s.accel[i])  # the rest read exactly
    # record info: shown, exit 2 with one line on stderr
    assert main(["record", "info", str(bad)]) == 2
    out, err = capsys.readouterr()
    assert f"DAMAGED: chunk at byte {off}" in out and d.reason in out and "data quality: degraded" in out
    assert len(err.strip().splitlines()) == 1 and "damaged MCAP file" in err
    assert main(["record", "info", str(bad), "--json"]) == 2
    info = json.loads(capsys.readouterr().out)
    assert info["corrupt_chunks"] == 1 and info["lost_ranges"][0]["start_s"] == pytest.approx(t0 * 1e-9)
    assert set(info["lost_ranges"][0]) == LOST_RANGE_KEYS  # as docs/contracts.md documents them
    assert info["data_quality"]["verdict"] == "degraded"


@pytest.mark.parametrize("where", ["summary", "footer", "chunk index"])
def test_a_damaged_summary_loses_nothing(small_run: bytes, tmp_path: Path, where: str) -> None:
    recs = _top_records(small_run)
    data_end = next(p for p, op, _ in recs if op == Opcode.DATA_END)
    data = bytearray(small_run)
    if where == "footer":
        data[-12] ^= 0xFF
    elif where == "chunk index":
        p, _, n = next(r for r in recs if r[1] == Opcode.CHUNK_INDEX)
        data[p] ^= 0xFF  # its opcode
    else:
        data[data_end + 13 + 3] ^= 0x40  # the first summary record's length
    rec = read_recording(_write(tmp_path, data))
    intact = read_recording(_write(tmp_path, small_run, "intact.mcap"))
    assert rec.summary.messages == intact.summary.messages and not rec.quality.damage
    assert not rec.truncated and rec.quality.verdict in ("good", "degraded")
    assert {n: s.counter.size for n, s in rec.sensors.items()} == {n: s.counter.size for n, s in intact.sensors.items()}


@pytest.mark.parametrize("how", ["insert", "length", "opcode", "zero-run"])
def test_resynchronises_after_damaged_bytes(small_run: bytes, tmp_path: Path, how: str) -> None:
    chunks = _chunks(small_run)
    off, length, t0, t1 = chunks[3]
    data = bytearray(small_run)
    if how == "insert":
        data[off + 100:off + 100] = b"\x06inserted bytes\x00" * 5
    elif how == "length":
        data[off + 4] ^= 0x01  # the chunk's length prefix: + 2**24 bytes, past the next chunks
    elif how == "opcode":
        data[off] = 0x55
    else:
        data[off:off + length] = bytes(length)
    rec = read_recording(_write(tmp_path, data))
    assert rec.summary.extent.chunks == len(chunks) - 1, rec.quality.damage
    (d,) = rec.quality.damage
    assert d.offset == off and d.start_s <= t0 * 1e-9 + 1e-9 and d.end_s >= t1 * 1e-9 - 1e-9
    assert rec.quality.verdict in ("degraded", "insufficient")
    assert rec.quality.lost_time_s > 0


def test_too_much_damage_is_insufficient_and_ident_says_unknown(small_run: bytes, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    data = bytearray(small_run)
    for off, length, _, _ in _chunks(small_run)[2:6]:
        data[off + length // 2] ^= 0x10
    bad = _write(tmp_path, data)
    q = read_recording(bad).quality
    assert q.verdict == "insufficient" and q.lost_time_s > MAX_LOST_TIME_FRACTION * q.span_s
    assert "lost in damaged chunks" in q.why()
    code = main(["ident", "frf", str(bad), "--quiet", "--csv", str(tmp_path / "frf.csv")])
    err = capsys.readouterr().err
    assert code == 3 and "unknown: insufficient data" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "frf.csv").exists()


# --------------------------------------------------------------------------- identification on a damaged set
AXES = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")


@pytest.fixture(scope="module")
def six_sweeps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, tuple[int, int]]:
    """Six sweeps (2–30 Hz, 8 oct/min) and a copy of the set whose Tz run has one chunk in the middle
    corrupt (near the Tz mode, 8 Hz).  Returns (intact folder, damaged folder, lost (t0, t1) ns)."""
    root = tmp_path_factory.mktemp("six")
    for i, a in enumerate(AXES):
        amp = "0.3g" if a.startswith("T") else "0.5deg"
        assert main(["bench", "sweep", "--axis", a, "--from", "2", "--to", "30", "--rate", "8", "--amplitude", amp,
                     "--sim", "--quiet", "--seed", str(i + 1), "-o", str(root / f"{a}.mcap")]) == 0
    data = bytearray((root / "Tz.mcap").read_bytes())
    chunks = _chunks(bytes(data))
    off, length, t0, t1 = chunks[len(chunks) // 2]
    data[off + 200] ^= 0xFF
    (root / "bad").mkdir()
    (root / "bad" / "Tz.mcap").write_bytes(bytes(data))
    return root, root / "bad", (t0, t1)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fft", "tracking"])
def test_identification_with_one_corrupt_chunk_gives_the_same_modes(six_sweeps: tuple[Path, Path, tuple[int, int]],
                                                                    paper_spec: IsolatorSpec, method: str) -> None:
    """Both sweep methods give every mode within 0.5 % of the intact set's.

    Tracking: the blocks with the hole in them are re-estimated from the samples present, at their mean
    drive frequency, and the six runs stay on one grid.  (Before, a 1e-4 shift of those blocks' nominal
    frequencies, from the drive trace bridged across the hole, sent all six runs onto a new 100-line log
    grid; the Rz mode, ζ ≈ 0.88 and ±2.2 Hz standard deviation on 50 lines, moved 2.3 % with the grid.)
    """
    from bench.recording.analysis import frf_from_recordings
    from ident.identification.modal.estimate import estimate_modes

    root, bad, (t0, t1) = six_sweeps
    damaged = read_recording(bad / "Tz.mcap")
    assert damaged.quality.corrupt_chunks == 1 and damaged.quality.damage[0].start_s == pytest.approx(t0 * 1e-9)
    weights = np.diag(paper_spec.isolator.mass.mass_matrix(np.zeros(3)))

    def modes(paths: list[Path]) -> dict[str, float]:
        frf, _ = frf_from_recordings(paths, sweep_method=method)
        return {m.dof: m.damped_hz for m in estimate_modes(frf, label_weights=weights).modes}

    intact = modes([root / f"{a}.mcap" for a in AXES])
    salvaged = modes([bad / "Tz.mcap" if a == "Tz" else root / f"{a}.mcap" for a in AXES])
    assert sorted(intact) == sorted(salvaged) == sorted(AXES)
    errors = {d: abs(salvaged[d] / intact[d] - 1) for d in AXES}
    assert max(errors.values()) < 0.005, errors


@pytest.mark.slow
def test_tracking_reestimates_the_blocks_the_hole_cut(six_sweeps: tuple[Path, Path, tuple[int, int]]) -> None:
    """The Tz run's blocks that overlap the lost range are re-estimated at the mean drive frequency of the
    samples left (moved towards the side that kept its samples), none outside it; the drive law is the
    recorded one, so the truth of each block's frequency is the controller's trace over its samples."""
    from bench.recording.analysis import excited_band, inner_band, run_inputs
    from ident.identification.frf.sine import sine_run

    root, bad, (t0, t1) = six_sweeps
    h = 0.0
    runs = {k: run_inputs(p) for k, p in (("intact", root / "Tz.mcap"), ("bad", bad / "Tz.mcap"))}
    est = {}
    for k, r in runs.items():
        assert r.drive is not None
        est[k] = sine_run(r.samples, r.drive, r.axis, h, band_hz=inner_band(excited_band(r)))
    assert est["intact"].reestimated is not None and not est["intact"].reestimated.any()
    moved = est["bad"].reestimated
    assert moved is not None and 1 <= np.count_nonzero(moved) <= 4
    assert est["bad"].frequencies_hz.size == est["intact"].frequencies_hz.size
    same = ~moved
    np.testing.assert_allclose(est["bad"].frequencies_hz[same], est["intact"].frequencies_hz[same], rtol=1e-3)
    # the moved lines lie around the drive frequency of the lost range
    drive = runs["intact"].drive
    assert drive is not None
    f_lo, f_hi = drive.frequency(np.array([t0 * 1e-9 - 1.0, t1 * 1e-9 + 1.0]))
    assert np.all((est["bad"].frequencies_hz[moved] > f_lo) & (est["bad"].frequencies_hz[moved] < f_hi))
    assert np.any(np.abs(est["bad"].frequencies_hz[moved] / est["intact"].frequencies_hz[moved] - 1) > 5e-3)


# --------------------------------------------------------------------------- fuzz
_MUTATION = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0.0, 1.0)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 7)), min_size=1,
                                        max_size=40)),
    st.tuples(st.just("insert"), st.tuples(st.floats(0.0, 1.0), st.binary(min_size=1, max_size=64))),
)


def _mutate(data: bytes, mutation: tuple[str, Any]) -> bytes:
    kind, arg = mutation
    out = bytearray(data)
    if kind == "truncate":
        return bytes(out[: int(arg * len(out))])
    if kind == "flip":
        for where, bit in arg:
            i = min(int(where * len(out)), len(out) - 1)
            out[i] ^= 1 << bit
        return bytes(out)
    where, blob = arg
    i = int(where * len(out))
    return bytes(out[:i] + blob + out[i:])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutation=_MUTATION)
def test_fuzz_damaged_recordings_never_traceback_nor_confident(small_run: bytes, tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str],
                                                               mutation: tuple[str, Any]) -> None:
    path = _write(tmp_path, _mutate(small_run, mutation))
    capsys.readouterr()
    for argv in (["record", "info", str(path)], ["record", "info", str(path), "--json"],
                 ["ident", "frf", str(path), "--quiet", "--csv", str(tmp_path / "frf.csv")]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code in (0, 1, 2, 3), (argv, code, err)
        assert len(err.strip().splitlines()) <= 1 and "Traceback" not in err, (argv, err)
        if argv[0] == "ident" and code == 0:
            quality = read_recording(path).quality
            assert quality.sufficient, quality.why()  # never an FRF from data the verdict calls insufficient
