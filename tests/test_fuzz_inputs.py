"""Fuzzing every input kind (issue 12): each command exits 0, 1, 2 or 3 with at most one stderr line.

Isolator and procedure TOML (values and keys of the shipped files mutated), command values
(``model --misalign/--degraded-leg``, ``bench sweep --from/--to/--rate/--amplitude`` with the session
stubbed), tlogs (truncated, bit-flipped, bytes inserted) through ``health replay``, and UFF files (truncated,
bit-flipped) through ``ident modal`` / ``ident update``.  Never a traceback, and never an intact or leg
verdict when the data-quality verdict says the data are insufficient.  Bounded: a few dozen examples per
kind, ``deadline=None``; in-process through :func:`procedures.cli.main`, plus one subprocess per kind.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bench.session import BenchSession, SessionResult
from ident.errors import InputError
from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.identification.uff import write_uff
from ident.model.isolator_file import default_isolator_path, load_isolator
from procedures.cli import main
from procedures.procedure_file import load_procedure

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parent.parent
ISOLATOR = REPO / "procedures" / "isolators" / "paper.toml"
PROCEDURE = REPO / "procedures" / "paper_acceptance.toml"
CODES = {0, 1, 2, 3}
FUZZ = settings(max_examples=25, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def cli(argv: list[str]) -> tuple[int, str, str]:
    """Run the CLI in this process: (exit code, stdout, stderr); any escaping exception fails the test."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def check_outcome(code: int, err: str) -> None:
    assert code in CODES, (code, err)
    assert len(err.strip().splitlines()) <= 1, err
    assert "Traceback" not in err


def subprocess_cli(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "procedures.cli", *argv], cwd=REPO, capture_output=True, text=True,
                          timeout=300)


# ---------------------------------------------------------------- TOML ----------------------------------------

TOML_VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "0", "-0.0", "1e-308", "-1", "100000", "1e9",
                     "9223372036854775807", '""', '"x"', "true", "[]", "[1.0, 2.0]", "{}", "[[]]", '"grouped"',
                     "[nan, nan, nan]", "{ xx = 1e308 }", "= =", "[1.0,"]),
    st.floats(allow_nan=False, allow_infinity=False).map(lambda x: repr(float(x))),
    st.integers(min_value=-(2 ** 63), max_value=2 ** 63 - 1).map(str),
)
ASSIGNMENT = re.compile(r"^(\s*)([A-Za-z_][\w-]*)(\s*=\s*)(.+?)(\s*#.*)?$")


def assignment_lines(text: str) -> list[int]:
    return [i for i, line in enumerate(text.splitlines()) if ASSIGNMENT.match(line)]


@st.composite
def mutated_toml(draw: st.DrawFn, text: str) -> str:
    """``text`` with one to three assignments changed: a new value, a misspelt key, or the line removed."""
    lines = text.splitlines()
    rows = assignment_lines(text)
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.sampled_from(rows))
        m = ASSIGNMENT.match(lines[i])
        if m is None:  # already removed
            continue
        how = draw(st.sampled_from(["value", "value", "key", "drop"]))
        if how == "value":
            lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{draw(TOML_VALUES)}"
        elif how == "key":
            key = m.group(2)
            pos = draw(st.integers(0, len(key)))
            lines[i] = f"{m.group(1)}{key[:pos]}{draw(st.sampled_from('xs_'))}{key[pos:]}{m.group(3)}{m.group(4)}"
        else:
            lines[i] = ""
    return "\n".join(lines) + "\n"


ISO_TEXT = ISOLATOR.read_text()
PROC_TEXT = PROCEDURE.read_text().replace('isolator = "isolators/paper.toml"',
                                         f'isolator = "{default_isolator_path()}"')


def test_the_mutations_start_from_files_that_load() -> None:
    assert load_isolator(ISOLATOR).isolator.n_legs == 8
    assert len(assignment_lines(ISO_TEXT)) > 15 and len(assignment_lines(PROC_TEXT)) > 20


@FUZZ
@given(text=mutated_toml(ISO_TEXT))
def test_fuzzed_isolator_files(tmp_path: Path, text: str) -> None:
    path = tmp_path / "iso.toml"
    path.write_text(text)
    code, out, err = cli(["model", "--isolator", str(path), "--json"])
    check_outcome(code, err)
    if code == 0:
        assert json.loads(out)["modes"]
    elif code == 2:
        assert err.startswith("isobench: error:")


@FUZZ
@given(text=mutated_toml(PROC_TEXT))
def test_fuzzed_procedure_files(tmp_path: Path, text: str) -> None:
    path = tmp_path / "proc.toml"
    path.write_text(text)
    (tmp_path / "benches").mkdir(exist_ok=True)
    (tmp_path / "benches" / "sim.toml").write_text((REPO / "procedures" / "benches" / "sim.toml").read_text())
    try:
        load_procedure(path)
    except InputError as exc:  # the CLI turns exactly these into one line and exit 2
        assert "\n" not in str(exc).strip() and str(exc)


def test_one_damaged_isolator_file_in_a_subprocess(tmp_path: Path) -> None:
    path = tmp_path / "iso.toml"
    path.write_text(ISO_TEXT.replace("groups = 4", "groups = nan").replace("mass_kg = 25.0", "mass_kgg = 1e308"))
    proc = subprocess_cli("model", "--isolator", str(path))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------- command values -------------------------------

NUMBER_TEXT = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "0", "-0", "1e308", "-1", "", " ", "1e-320", "0x10", "1_000", "abc",
                     "3.5", "1e3", "2:3", "g"]),
    st.floats().map(repr), st.integers(-10 ** 6, 10 ** 6).map(str),
)


@FUZZ
@given(leg=NUMBER_TEXT, value=NUMBER_TEXT, option=st.sampled_from(["--misalign", "--degraded-leg"]),
       sub=st.sampled_from([[], ["transmissibility", "--points", "2"]]))
def test_fuzzed_model_fault_values(leg: str, value: str, option: str, sub: list[str]) -> None:
    code, _, err = cli(["model", *sub, f"{option}={leg}:{value}", "--json"])
    check_outcome(code, err)


@pytest.fixture
def stubbed_session(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    seen: list[object] = []

    def no_run(self: BenchSession, request: object, output: object, timeout_s: float | None = None) -> SessionResult:
        seen.append(request)
        return SessionResult(str(output), False, None, 1.0, 1.0, 0, {}, {}, {}, {}, {}, [])

    monkeypatch.setattr(BenchSession, "run", no_run)  # the sweep's validation, not its simulation
    return seen


AMPLITUDE = st.one_of(NUMBER_TEXT, NUMBER_TEXT.map(lambda s: s + "g"), st.sampled_from(["500g", "nang", "-1g", "g"]))


@FUZZ
@given(lo=NUMBER_TEXT, hi=NUMBER_TEXT, rate=NUMBER_TEXT, amplitude=AMPLITUDE)
def test_fuzzed_bench_sweep_values(tmp_path: Path, stubbed_session: list[object], lo: str, hi: str, rate: str,
                                   amplitude: str) -> None:
    code, _, err = cli(["bench", "sweep", "--axis", "Tx", f"--from={lo}", f"--to={hi}", f"--rate={rate}",
                        f"--amplitude={amplitude}", "--sim", "--quiet", "-o", str(tmp_path / "s.mcap")])
    check_outcome(code, err)


def test_one_bad_command_value_in_a_subprocess() -> None:
    proc = subprocess_cli("model", "transmissibility", "--misalign", "2:inf")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


# ---------------------------------------------------------------- tlogs ----------------------------------------


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    path = tmp_path_factory.mktemp("fuzz") / "broken.tlog"
    assert main(["health", "simulate", "--duration", "6", "--seed", "4", "--fault", "broken-leg:2@2",
                 "-o", str(path)]) == 0
    return path.read_bytes()


@st.composite
def damaged(draw: st.DrawFn, raw: bytes, allow_flips: bool = True) -> bytes:
    """Truncated, bit-flipped or with bytes inserted (one to three of them, in any order)."""
    buf = bytearray(raw)
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["cut", "flip", "insert"] if allow_flips else ["cut", "insert"]))
        if how == "cut":
            buf = buf[: draw(st.integers(0, len(buf)))]
        elif how == "flip":
            rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
            for pos in rng.integers(0, max(len(buf), 1) * 8, draw(st.sampled_from([1, 10, 300, 5000, 40_000]))):
                if buf:
                    buf[int(pos) // 8] ^= 1 << (int(pos) % 8)
        else:
            at = draw(st.integers(0, len(buf)))
            buf[at:at] = draw(st.binary(min_size=1, max_size=2000))
    return bytes(buf)


def check_replay(code: int, out: str, err: str) -> None:
    check_outcome(code, err)
    if code == 2:
        assert out == "" and err.startswith("isobench: error:")
        return
    f = json.loads(out)["flights"][0]
    q = f["data_quality"]
    if q["verdict"] == "insufficient":
        assert f["final"]["state"] == "unknown" and code == 3
    if f["final"]["state"] == "unknown":
        assert code == 3
    else:
        assert q["verdict"] == "sufficient" and code in (0, 1)


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_tlogs(tmp_path: Path, flight_log: bytes, data: st.DataObject) -> None:
    path = tmp_path / "fuzz.tlog"
    path.write_bytes(data.draw(damaged(flight_log)))
    code, out, err = cli(["health", "replay", str(path), "--json", "--quiet"])
    check_replay(code, out, err)


def test_one_damaged_tlog_in_a_subprocess(tmp_path: Path, flight_log: bytes) -> None:
    buf = bytearray(flight_log[: len(flight_log) * 2 // 3])
    rng = np.random.default_rng(1)
    for pos in rng.integers(0, len(buf) * 8, 8000):
        buf[int(pos) // 8] ^= 1 << (int(pos) % 8)
    path = tmp_path / "bad.tlog"
    path.write_bytes(bytes(buf))
    proc = subprocess_cli("health", "replay", str(path), "--json")
    assert proc.returncode == 3 and proc.stderr == ""
    f = json.loads(proc.stdout)["flights"][0]
    assert f["data_quality"]["verdict"] == "insufficient" and f["final"]["state"] == "unknown"


# ---------------------------------------------------------------- UFF ------------------------------------------


@pytest.fixture(scope="module")
def uff_bytes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    spec = load_isolator(ISOLATOR)
    f = np.linspace(0.5, 60.0, 300)
    h = model_transmissibility_at_payload_centre(spec.isolator.with_degraded_leg(6, 0.6), "rigid-body", f)
    d = tmp_path_factory.mktemp("uff")
    out = {}
    for binary in (True, False):
        path = d / f"leg6_{binary}.uff"
        write_uff(path, MeasuredFRF(f, h), binary=binary)
        out["binary" if binary else "ascii"] = path.read_bytes()
    return out


UFF_COMMANDS: dict[str, Callable[[str], list[str]]] = {
    "modal": lambda p: ["ident", "modal", p, "--json", "--max-order", "12", "--band", "1:50"],
    "update": lambda p: ["ident", "update", p, "--isolator", str(ISOLATOR), "--json"],
}


def test_the_intact_uff_is_read(tmp_path: Path, uff_bytes: dict[str, bytes]) -> None:
    path = tmp_path / "ok.uff"
    path.write_bytes(uff_bytes["ascii"])
    code, out, err = cli(UFF_COMMANDS["modal"](str(path)))
    assert code == 0 and err == "" and json.loads(out)


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data(), which=st.sampled_from(["binary", "ascii"]), command=st.sampled_from(sorted(UFF_COMMANDS)))
def test_fuzzed_uff_files(tmp_path: Path, uff_bytes: dict[str, bytes], data: st.DataObject, which: str,
                          command: str) -> None:
    path = tmp_path / "fuzz.uff"
    raw = uff_bytes[which]
    buf = bytearray(raw)
    how = data.draw(st.sampled_from(["cut", "flip", "both"]))
    if how in ("cut", "both"):
        buf = buf[: data.draw(st.integers(0, len(buf)))]
    if how in ("flip", "both") and buf:
        rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 32 - 1)))
        for pos in rng.integers(0, len(buf) * 8, data.draw(st.sampled_from([1, 8, 100]))):
            buf[int(pos) // 8] ^= 1 << (int(pos) % 8)
    path.write_bytes(bytes(buf))
    code, _, err = cli(UFF_COMMANDS[command](str(path)))
    check_outcome(code, err)


@pytest.fixture(scope="module")
def uff_time_history_bytes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """Three time histories (a force on node 5, two responses) written by pyuff, binary and ASCII."""
    import pyuff
    from scipy.signal import butter, lfilter

    rng = np.random.default_rng(4)
    force = rng.standard_normal(2048)
    b, a = butter(2, [0.1, 0.3], "bandpass")
    chans = [(5, 3, force, 13), (11, 3, lfilter(b, a, force), 12), (12, -2, -lfilter(b, a, force) ** 2, 12)]
    d = tmp_path_factory.mktemp("uff_th")
    out = {}
    for binary in (1, 0):
        path = d / f"th_{binary}.uff"
        pyuff.UFF(str(path)).write_sets([pyuff.prepare_58(
            binary=binary, func_type=1, rsp_node=n, rsp_dir=dr, ref_node=0, ref_dir=0, data=y,
            x=np.arange(y.size) * 1e-3, id1="fuzz", rsp_ent_name="ch", ref_ent_name="NONE", ord_data_type=4,
            abscissa_spacing=1, abscissa_min=0.0, abscissa_inc=1e-3, abscissa_spec_data_type=17,
            ordinate_spec_data_type=t, orddenom_spec_data_type=0) for n, dr, y, t in chans], mode="add")
        out["binary" if binary else "ascii"] = path.read_bytes()
    return out


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data(), which=st.sampled_from(["binary", "ascii"]))
def test_fuzzed_uff_time_histories(tmp_path: Path, uff_time_history_bytes: dict[str, bytes], data: st.DataObject,
                                   which: str) -> None:
    """Time histories with a reference (H1 through the Welch estimator): cut, bit-flipped, or both."""
    path = tmp_path / "fuzz_th.uff"
    buf = bytearray(uff_time_history_bytes[which])
    how = data.draw(st.sampled_from(["cut", "flip", "both"]))
    if how in ("cut", "both"):
        buf = buf[: data.draw(st.integers(0, len(buf)))]
    if how in ("flip", "both") and buf:
        rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 32 - 1)))
        for pos in rng.integers(0, len(buf) * 8, data.draw(st.sampled_from([1, 8, 100]))):
            buf[int(pos) // 8] ^= 1 << (int(pos) % 8)
    path.write_bytes(bytes(buf))
    code, _, err = cli(["ident", "frf", str(path), "--reference", "5:+Z", "--csv", str(tmp_path / "h.csv")])
    check_outcome(code, err)


def test_the_intact_uff_time_histories_are_read(tmp_path: Path, uff_time_history_bytes: dict[str, bytes]) -> None:
    path = tmp_path / "th.uff"
    path.write_bytes(uff_time_history_bytes["ascii"])
    code, out, err = cli(["ident", "frf", str(path), "--reference", "5:+Z", "--csv", str(tmp_path / "h.csv")])
    assert code == 0 and err == "" and "FRF 2×1 (H1, accelerance)" in out


def test_one_damaged_uff_in_a_subprocess(tmp_path: Path, uff_bytes: dict[str, bytes]) -> None:
    path = tmp_path / "cut.uff"
    path.write_bytes(uff_bytes["binary"][: len(uff_bytes["binary"]) // 3])
    proc = subprocess_cli(*UFF_COMMANDS["modal"](str(path)))
    assert proc.returncode in CODES and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) <= 1
