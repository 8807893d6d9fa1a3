"""One fault grammar: every spec form through the parser and through every command that takes faults.

The commands: ``isobench model``, ``isobench model transmissibility``, ``isobench bench sweep --sim``,
``isobench campaign run --sim`` and ``isobench health simulate``.  A bad spec gives the same one-line
error everywhere, exit 2, before anything is simulated or written; a valid spec is accepted wherever it
applies and refused in one line (naming where) wherever it does not.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from bench.faults import (
    BENCH,
    FLIGHT,
    MODEL,
    DeviceFault,
    Fault,
    FaultSpecError,
    FrameFault,
    LegFault,
    SensorFault,
    TimedFault,
    check_faults,
    leg_faults,
    parse_fault,
    parse_faults,
)
from bench.session import BenchSession, SessionResult
from bench.sim.flight import FlightSimConfig, simulate_flight
from ident.model.isolator_file import IsolatorSpec
from procedures.campaign import STATE_FILE, start_campaign
from procedures.cli import main

ROOT = Path(__file__).resolve().parents[1]
PROCEDURE = ROOT / "procedures" / "paper_acceptance.toml"
N_LEGS = 8  # the paper's isolator, used by every command's default

VALID: list[tuple[str, Fault]] = [
    ("broken-leg:6", LegFault("broken-leg", 6)),
    ("broken-leg:3@60", LegFault("broken-leg", 3, time_s=60.0)),
    ("degraded-leg:3:0.6", LegFault("degraded-leg", 3, fraction=0.6)),
    ("degraded-leg:5:0.5@4.5", LegFault("degraded-leg", 5, fraction=0.5, time_s=4.5)),
    ("degraded-leg:1:1e-3", LegFault("degraded-leg", 1, fraction=0.001)),
    ("degrading-leg:3:0.6:1800@60", LegFault("degrading-leg", 3, fraction=0.6, time_s=60.0, ramp_s=1800.0)),
    ("degrading-leg:2:0:30", LegFault("degrading-leg", 2, fraction=0.0, ramp_s=30.0)),
    ("misalign:2:1.5", LegFault("misalign", 2, angle_deg=1.5)),
    ("misalign:8:-180", LegFault("misalign", 8, angle_deg=-180.0)),
    ("drop-frames:0.01", FrameFault("drop-frames", 0.01)),
    ("duplicate-frames:0", FrameFault("duplicate-frames", 0.0)),
    ("delay-frames:1:500us", FrameFault("delay-frames", 1.0, 0.0005)),
    ("corrupt-frames:0.001", FrameFault("corrupt-frames", 0.001)),
    ("silent:shaker", DeviceFault("silent", "shaker")),
    ("silent:payload_1@2", DeviceFault("silent", "payload_1", 2.0)),
    ("no-heartbeat:stage@2.5", DeviceFault("no-heartbeat", "stage", 2.5)),
    ("over-travel:12.5", TimedFault("over-travel", 12.5)),
    ("saturate:payload_1", SensorFault("saturate", "payload_1")),
]

# (spec, what the one-line error must say); every one is refused by every command with the same text
BAD = [
    ("", "unknown fault"),
    ("garbage", "unknown fault 'garbage'"),
    ("broken-leg", "expected broken-leg:N[@T]"),
    ("broken-leg:6:7", "expected broken-leg:N[@T]"),
    ("broken-leg:0", "leg must be a number from 1"),
    ("broken-leg:-1", "leg must be a number from 1"),
    ("broken-leg:x", "leg must be a number from 1"),
    ("broken-leg:²", "leg must be a number from 1"),
    ("broken-leg:9", "no leg 9, the isolator has 8 legs"),
    ("degraded-leg:12:0.5", "no leg 12, the isolator has 8 legs"),
    ("misalign:9:1", "no leg 9, the isolator has 8 legs"),
    ("broken-leg:6@", "expected broken-leg:N[@T]"),
    ("broken-leg:6@-1", "time T must be ≥ 0"),
    ("broken-leg:6@nan", "time T (s) must be a finite number"),
    ("broken-leg:6@inf", "time T (s) must be a finite number"),
    ("degraded-leg:3", "expected degraded-leg:N:FRACTION[@T]"),
    ("degrading-leg:3:0.6", "expected degrading-leg:N:FRACTION:RAMP[@T]"),
    ("degrading-leg:3:1:60", "FRACTION must lie in [0, 1)"),
    ("degrading-leg:3:0.6:0", "RAMP must be a positive time"),
    ("degrading-leg:3:0.6:inf", "RAMP (s) must be a finite number"),
    ("degraded-leg:3:0", "FRACTION must lie strictly between 0 and 1"),
    ("degraded-leg:3:1", "FRACTION must lie strictly between 0 and 1"),
    ("degraded-leg:3:1.5", "FRACTION must lie strictly between 0 and 1"),
    ("degraded-leg:3:-0.5", "FRACTION must lie strictly between 0 and 1"),
    ("degraded-leg:3:nan", "FRACTION must be a finite number, got 'nan'"),
    ("degraded-leg:3:inf", "FRACTION must be a finite number, got 'inf'"),
    ("degraded-leg:3:half", "FRACTION must be a number, got 'half'"),
    ("misalign:2:nan", "angle DEG must be a finite number, got 'nan'"),
    ("misalign:2:-inf", "angle DEG must be a finite number, got '-inf'"),
    ("misalign:2:181", "angle DEG must lie in [-180, 180]"),
    ("misalign:2:1.5@3", "misalign takes no @T"),
    ("drop-frames:nan", "probability P must be a finite number"),
    ("drop-frames:1.5", "probability P must lie in [0, 1]"),
    ("corrupt-frames:-0.1", "probability P must lie in [0, 1]"),
    ("drop-frames:0.1@2", "drop-frames takes no @T"),
    ("delay-frames:0.1", "expected delay-frames:P:D"),
    ("delay-frames:0.1:soon", "delay D must be a duration like 5ms"),
    ("delay-frames:0.1:-5ms", "delay D must be a duration like 5ms"),
    ("delay-frames:0.1:1e999s", "delay D must be finite"),
    ("silent:", "expected silent:DEVICE[@T]"),
    ("silent:2shaker", "DEVICE must be a name"),
    ("no-heartbeat:stage@nan", "time T (s) must be a finite number"),
    ("over-travel:-1", "time T must be ≥ 0"),
    ("over-travel:inf", "time T (s) must be a finite number"),
    ("saturate:", "expected saturate:SENSOR"),
]

# where each valid spec applies
APPLIES: dict[str, Callable[[Fault], bool]] = {
    "model": lambda f: isinstance(f, LegFault) and f.time_s == 0 and f.kind != "degrading-leg",
    "bench": lambda f: not (isinstance(f, LegFault) and (f.time_s > 0 or f.kind == "degrading-leg")),
    "flight": lambda f: isinstance(f, LegFault) and f.kind != "misalign",
}


def commands(tmp: Path, *specs: str) -> dict[str, list[str]]:
    """Every command that takes faults, with ``specs`` and otherwise the cheapest arguments."""
    f = [a for spec in specs for a in ("--fault", spec)]
    return {
        "model": ["model", "--json", *f],
        "model transmissibility": ["model", "transmissibility", "--points", "2", "--json", *f],
        "bench sweep": ["bench", "sweep", "--axis", "Tx", "--from", "5", "--to", "10", "--amplitude", "0.05g",
                        "--sim", "--quiet", *f, "-o", str(tmp / "sweep.mcap")],
        "campaign run": ["campaign", "run", str(PROCEDURE), "--sim", "--quiet", *f, "-o", str(tmp / "campaign")],
        "health simulate": ["health", "simulate", "--duration", "1", *f, "-o", str(tmp / "f.tlog")],
    }


def run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def error_text(spec: str) -> str:
    with pytest.raises(FaultSpecError) as exc:
        parse_fault(spec, n_legs=N_LEGS)
    return str(exc.value)


# ------------------------------------------------------------------ the parser
@pytest.mark.parametrize("text, expected", VALID)
def test_valid_specs_parse_and_round_trip(text: str, expected: Fault) -> None:
    f = parse_fault(text, n_legs=N_LEGS)
    assert f == expected
    assert parse_fault(f.spec) == f
    assert parse_fault(f"  {text}  ") == f


@pytest.mark.parametrize("text, needle", BAD)
def test_bad_specs_raise_one_line_naming_the_spec(text: str, needle: str) -> None:
    msg = error_text(text)
    assert msg.startswith(f"fault {text!r}: ") and needle in msg and "\n" not in msg


def test_the_scopes_take_what_applies() -> None:
    for text, fault in VALID:
        for name, scope in (("model", MODEL), ("bench", BENCH), ("flight", FLIGHT)):
            if APPLIES[name](fault):
                assert parse_fault(text, scope, N_LEGS) == fault
            else:
                with pytest.raises(FaultSpecError, match=f"^fault {text!r}: {scope.name} ") as exc:
                    parse_fault(text, scope, N_LEGS)
                assert "\n" not in str(exc.value)
                with pytest.raises(FaultSpecError):  # the same check on the parsed fault
                    check_faults([fault], scope, N_LEGS)


def test_stiffness_fault_is_broken_or_degraded_and_validated() -> None:
    assert LegFault.stiffness_fault(3, 0.0, 5.0) == parse_fault("broken-leg:3@5")
    assert LegFault.stiffness_fault(3, 0.5) == parse_fault("degraded-leg:3:0.5")
    assert LegFault.stiffness_fault(3, 0.5).state == "leg_degraded"
    with pytest.raises(FaultSpecError, match="strictly between"):
        LegFault.stiffness_fault(3, 1.0)


def test_a_flight_refuses_what_it_cannot_simulate(paper_spec: IsolatorSpec) -> None:
    for fault in leg_faults(parse_faults(["misalign:2:1.5", "broken-leg:9"])):
        with pytest.raises(FaultSpecError, match=f"fault '{fault.spec}'"):
            simulate_flight(paper_spec, FlightSimConfig(duration_s=1.0, faults=(fault,)))


# ------------------------------------------------------------------ every command
@pytest.mark.parametrize("spec, needle", BAD)
def test_a_bad_spec_gets_the_same_line_from_every_command(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                          spec: str, needle: str) -> None:
    expected = f"isobench: error: {error_text(spec)}\n"
    for name, argv in commands(tmp_path, spec).items():
        code, out, err = run(capsys, argv)
        assert (code, err) == (2, expected), name
        assert out == ""
    assert not list(tmp_path.iterdir())  # refused before anything was simulated or written


@pytest.mark.parametrize("specs, needle", [
    (("broken-leg:3", "degraded-leg:3:0.5"), "fault 'degraded-leg:3:0.5': leg 3 already has 'broken-leg:3' "
                                             "(one stiffness fault per leg)"),
    (("degraded-leg:3:0.5", "degraded-leg:3:0.7"), "leg 3 already has 'degraded-leg:3:0.5'"),
])
def test_one_stiffness_fault_per_leg_everywhere(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                specs: tuple[str, ...], needle: str) -> None:
    with pytest.raises(FaultSpecError) as exc:
        parse_faults(specs)
    assert needle in str(exc.value)
    for name, argv in commands(tmp_path, *specs).items():
        assert run(capsys, argv) == (2, "", f"isobench: error: {exc.value}\n"), name
    assert not list(tmp_path.iterdir())
    # a flight may degrade a leg and break it later, and misalign is a fault of its own
    assert len(parse_faults(["degraded-leg:3:0.5@10", "broken-leg:3@20"], FLIGHT)) == 2
    assert len(parse_faults(["degraded-leg:3:0.5", "misalign:3:1"], MODEL)) == 2
    with pytest.raises(FaultSpecError, match="at 20 s"):
        parse_faults(["degraded-leg:3:0.5@20", "broken-leg:3@20"], FLIGHT)


def test_the_model_flags_are_the_same_specs(capsys: pytest.CaptureFixture[str]) -> None:
    for flags, spec in ((["--broken-leg", "6"], "broken-leg:6"), (["--degraded-leg", "3:0.6"], "degraded-leg:3:0.6"),
                        (["--misalign", "2:1.5"], "misalign:2:1.5")):
        _, by_flag, _ = run(capsys, ["model", "--json", *flags])
        _, by_spec, _ = run(capsys, ["model", "--json", "--fault", spec])
        assert json.loads(by_flag) == json.loads(by_spec)
    _, intact, _ = run(capsys, ["model", "--json"])
    assert json.loads(by_spec) != json.loads(intact)
    for flags, spec in ((["--misalign", "2:nan"], "misalign:2:nan"), (["--degraded-leg", "3:1"], "degraded-leg:3:1"),
                        (["--broken-leg", "9"], "broken-leg:9"), (["--broken-leg", "6@5"], "broken-leg:6@5")):
        code, _, err = run(capsys, ["model", *flags])
        assert code == 2
        assert err == run(capsys, ["model", "--fault", spec])[2] and err.startswith(f"isobench: error: fault {spec!r}")


@pytest.mark.parametrize("spec, fault", VALID)
def test_valid_specs_are_taken_where_they_apply(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch, spec: str, fault: Fault) -> None:
    seen: list[list[Fault]] = []

    def no_run(self: BenchSession, request: object, output: object, timeout_s: float | None = None) -> SessionResult:
        seen.append(list(self.faults))
        return SessionResult(str(output), False, None, 1.0, 1.0, 0, {}, {}, {}, {}, {}, [])

    monkeypatch.setattr(BenchSession, "run", no_run)  # the bench sweep's parsing, not its simulation
    argv = commands(tmp_path, spec)
    for name, scope, applies in (("model", MODEL, APPLIES["model"]), ("model transmissibility", MODEL,
                                 APPLIES["model"]), ("bench sweep", BENCH, APPLIES["bench"])):
        code, _, err = run(capsys, argv[name])
        if applies(fault):
            assert code == 0, (name, err)
        else:
            assert code == 2 and err.startswith(f"isobench: error: fault {spec!r}: {scope.name} "), (name, err)
            assert err.count("\n") == 1
    assert seen == ([[fault]] if APPLIES["bench"](fault) else [])
    # the campaign: validated and stored (running it is test_campaign's job)
    if APPLIES["bench"](fault):
        out = start_campaign(PROCEDURE, tmp_path / "c", simulate=True, faults=(spec,))
        assert json.loads((out / STATE_FILE).read_text())["settings"]["faults"] == [spec]
    else:
        with pytest.raises(FaultSpecError, match=f"^fault {spec!r}: {BENCH.name} "):
            start_campaign(PROCEDURE, tmp_path / "c", simulate=True, faults=(spec,))
    # the flight: refused in one line, or simulated (1 s) and echoed
    code, out_text, err = run(capsys, argv["health simulate"])
    if APPLIES["flight"](fault):
        assert code == 0, err
        assert json.loads(out_text)["faults"] == [fault.spec]
    else:
        assert code == 2 and err.startswith(f"isobench: error: fault {spec!r}: {FLIGHT.name} ")
        assert not (tmp_path / "f.tlog").exists()


@pytest.mark.parametrize("argv", [  # the in-process tests cover every command; two whole processes suffice
    ["model", "--misalign", "2:nan"],  # reached an SVD and gave a traceback before the one grammar
    ["health", "simulate", "--duration", "1", "--fault", "degraded-leg:3:1", "-o", "never.tlog"],
])
def test_the_process_exits_2_with_one_line_and_no_traceback(tmp_path: Path, argv: list[str]) -> None:
    proc = subprocess.run([sys.executable, "-m", "procedures.cli", *argv], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and proc.stderr.startswith("isobench: error: fault ")
    assert "Traceback" not in proc.stderr and not list(tmp_path.iterdir())
