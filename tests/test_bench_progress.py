"""``bench sweep``'s progress bar, drawn on a pseudo-terminal as an operator sees it: drive frequency and level."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hil_processes import isobench, run_on_terminal

pytestmark = pytest.mark.slow

#: ``sweep Tx:  69%|…| 7.0/10.2 s [00:02<00:01, 6.49 Hz, 0.2 g]`` → frequency, level, unit
POSTFIX = re.compile(r"sweep (?:Tx|Rx):[^\r\n\[]*\[[^\]]*?, (\d+\.\d+) Hz, ([-\d.e+]+) (g|deg)\]")


def sweep_progress(bench: list[str | Path], axis: str, amplitude: str, out: Path) -> list[tuple[float, float, str]]:
    """(drive frequency Hz, level, unit) of every bar a 4–10 Hz sweep drew.

    Bars are redrawn every 0.1 s of wall time and at least every 1/20 of the run's bench time (the
    simulated bench runs faster than real time); the sweep is slow (3 oct/min, 26 s of bench time).
    """
    code, stdout, terminal = run_on_terminal(isobench("bench", "sweep", *bench, "--axis", axis, "--from", "4", "--to",
                                                      "10", "--rate", "3", "--amplitude", amplitude, "--ramp", "0.2",
                                                      "-o", out), timeout_s=300)
    assert code == 0, stdout + terminal[-3000:]
    return [(float(f), float(v), u) for f, v, u in POSTFIX.findall(terminal)]


def check_sweep_progress(points: list[tuple[float, float, str]], level: float, unit: str) -> None:
    """The bars follow the sweep up the band and show the drive's level while it runs at full amplitude."""
    running = [(f, v, u) for f, v, u in points if 4.3 < f < 9.7]
    assert len(running) >= 5, points
    freqs = [f for f, _, _ in running]
    assert freqs == sorted(freqs) and freqs[-1] - freqs[0] > 3.0, freqs
    assert all(u == unit and v == pytest.approx(level, rel=0.01) for _, v, u in running), running


@pytest.mark.parametrize("axis, amplitude, level, unit", [("Tx", "0.2g", 0.2, "g"), ("Rx", "0.5deg", 0.5, "deg")])
def test_sweep_progress_shows_the_drive_frequency_and_level(tmp_path: Path, axis: str, amplitude: str, level: float,
                                                            unit: str) -> None:
    check_sweep_progress(sweep_progress(["--sim"], axis, amplitude, tmp_path / "run.mcap"), level, unit)
