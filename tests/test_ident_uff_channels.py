"""UFF from other tools: DOF maps, channel labels, time histories (H1 against a reference), quantities and
units, and the size limits checked before pyuff parses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import pyuff
from scipy import signal

from ident.errors import InputError
from ident.identification.comparison import model_transmissibility_at_payload_centre
from ident.identification.frf.types import MeasuredFRF
from ident.identification.uff import read_uff, write_uff
from ident.identification.uff_channels import load_dof_map, parse_inline_map
from ident.identification.uff_limits import MAX_FILE_BYTES, MAX_LINES_PER_RECORD, MAX_POINTS_PER_RECORD, MAX_RECORDS
from ident.model.isolator_file import IsolatorSpec
from procedures.cli import main

DOFS = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")
# A foreign numbering: payload DOFs on nodes 101…, base DOFs on node 201, two payload channels mounted
# the other way round (negative directions).
PAYLOAD_CH = {"Tx": (101, 1), "Ty": (101, 2), "Tz": (101, -3), "Rx": (102, 4), "Ry": (102, -5), "Rz": (102, 6)}
BASE_CH = {d: (201, k + 1) for k, d in enumerate(DOFS)}


def _one_line_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def _write_frf_records(path: Path, f: np.ndarray, elements: list[tuple[int, int, int, int, np.ndarray]],
                       ordinate: int, denominator: int, units: tuple[str, str] = ("NONE", "NONE")) -> None:
    """Type-4 records (rsp node, rsp dir, ref node, ref dir, data) written by pyuff's own writer."""
    sets = [pyuff.prepare_58(binary=1, func_type=4, rsp_node=rn, rsp_dir=rd, ref_node=fn, ref_dir=fd, data=d, x=f,
                             id1="other tool", rsp_ent_name="r", ref_ent_name="f", abscissa_spacing=1,
                             abscissa_spec_data_type=18, ordinate_spec_data_type=ordinate,
                             orddenom_spec_data_type=denominator, ordinate_axis_units_lab=units[0],
                             orddenom_axis_units_lab=units[1])
            for rn, rd, fn, fd, d in elements]
    pyuff.UFF(str(path)).write_sets(sets, mode="add")


@pytest.fixture(scope="module")
def model_h(paper_spec: IsolatorSpec) -> tuple[np.ndarray, np.ndarray]:
    f = np.linspace(0.5, 60.0, 300)
    return f, model_transmissibility_at_payload_centre(paper_spec.isolator, "rigid-body", f)


def _foreign_transmissibility(path: Path, f: np.ndarray, h: np.ndarray) -> None:
    """The 6×6 transmissibility as another tool writes it on PAYLOAD_CH / BASE_CH: a record in direction
    −d holds minus the +d data."""
    elements = []
    for o, out in enumerate(DOFS):
        rn, rd = PAYLOAD_CH[out]
        for i, inp in enumerate(DOFS):
            fn, fd = BASE_CH[inp]
            elements.append((rn, rd, fn, fd, h[:, o, i] * np.sign(rd)))
    _write_frf_records(path, f, elements, 12, 12, ("m/s2", "m/s2"))


def _inline_map() -> str:
    """The nodes' axes are the isolator's: every entry positive (records in −d are flipped on reading)."""
    items = [f"{n}:+{abs(d)}=payload.{dof}" for dof, (n, d) in PAYLOAD_CH.items()]
    items += [f"{n}:+{d}=base.{dof}" for dof, (n, d) in BASE_CH.items()]
    return ",".join(items)


def test_inline_map_reads_a_foreign_numbering(model_h: tuple[np.ndarray, np.ndarray], tmp_path: Path) -> None:
    f, h = model_h
    _foreign_transmissibility(tmp_path / "t.uff", f, h)
    plain = read_uff(tmp_path / "t.uff")  # no node-1/node-2 element: the channels keep their names
    assert plain.outputs[:3] == ("101:+X", "101:+Y", "101:+Z") and plain.inputs[0] == "201:+X"
    np.testing.assert_allclose(plain.matrix[:, 2, 0], h[:, 2, 0], rtol=1e-12)  # direction −3 flipped back
    frf = read_uff(tmp_path / "t.uff", parse_inline_map(_inline_map()))
    assert frf.outputs == DOFS and frf.inputs == DOFS
    assert frf.kind == "transmissibility" and frf.quantity == "transmissibility" and frf.units == ("m/s2", "m/s2")
    np.testing.assert_allclose(frf.matrix, h, rtol=1e-12, atol=0)


def test_map_directions_point_the_dof_either_way(model_h: tuple[np.ndarray, np.ndarray], tmp_path: Path) -> None:
    """An entry 101:-Z=payload.Tz says Tz points along node 101's −Z: a record 101:+Z is then −Tz."""
    f, h = model_h
    elements = [(101, 3, 201, 1, -h[:, 2, 0]), (101, 1, 201, 1, h[:, 0, 0])]
    _write_frf_records(tmp_path / "t.uff", f, elements, 0, 0)
    frf = read_uff(tmp_path / "t.uff", parse_inline_map("101:-Z=payload.Tz,101:+X=payload.Tx,201:+X=base.Tx"))
    assert frf.outputs == ("Tx", "Tz") and frf.inputs == ("Tx",)
    np.testing.assert_allclose(frf.matrix[:, :, 0], h[:, [0, 2], 0], rtol=1e-12)
    assert frf.kind == "transmissibility"  # type 4 from a payload DOF to a base DOF, data types unknown


def test_toml_map_and_update_find_the_weak_leg(paper_spec: IsolatorSpec, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    f = np.linspace(0.5, 60.0, 400)
    h = model_transmissibility_at_payload_centre(paper_spec.isolator.with_degraded_leg(3, 0.7), "rigid-body", f)
    _foreign_transmissibility(tmp_path / "t.uff", f, h)
    # The map's reference (for time histories) does not stop the FRF records from being read.
    lines = ['reference = "base.Tx"', "[payload]"] + [f'{d} = "{n}:{abs(d0):+d}"' for d, (n, d0) in PAYLOAD_CH.items()]
    lines += ["[base]"] + [f"{d} = {{node = {n}, direction = {d0}}}" for d, (n, d0) in BASE_CH.items()]
    (tmp_path / "map.toml").write_text("\n".join(lines) + "\n")
    iso = str(Path(__file__).resolve().parent.parent / "procedures" / "isolators" / "paper.toml")
    capsys.readouterr()
    assert main(["ident", "update", str(tmp_path / "t.uff"), "--dof-map", str(tmp_path / "map.toml"),
                 "--isolator", iso, "--json"]) == 0
    legs = json.loads(capsys.readouterr().out)["legs"]
    assert [leg["state"] for leg in legs] == ["nominal"] * 2 + ["degraded"] + ["nominal"] * 5
    assert legs[2]["stiffness_ratio"] == pytest.approx(0.7, rel=0.01)


@pytest.mark.parametrize("text,expected", [
    ("[payload]\nTzz = \"101:+Z\"\n", "unknown field (did you mean 'Tz'?"),
    ("[paylod]\nTz = \"101:+Z\"\n", "unknown field (did you mean 'payload'?"),
    ("[payload]\nTz = {node = 101.0, direction = 3}\n", "payload.Tz.node: expected an integer"),
    ("[payload]\nTz = {node = 101, direction = 7}\n", "payload.Tz.direction: must be ≤ 6"),
    ("[payload]\nTz = {node = 101, directon = 3}\n", "unknown field (did you mean 'direction'?"),
    ("[payload]\nTz = \"101:+Z\"\nTx = \"101:-Z\"\n", "channel 101:+Z mapped twice"),
    ("[payload]\nTz = \"101:+W\"\n", "payload.Tz: expected NODE:DIR"),
    ("[payload]\nTz = \"101:+Z\"\n[base]\nTz = \"101:+Z\"\n", "mapped twice"),
    ("reference = 3\n[payload]\nTz = \"1:+Z\"\n", "reference: expected a string"),
    ("", "no [payload] or [base] entry"),
])
def test_bad_toml_maps_are_one_line_errors(text: str, expected: str, model_h: tuple[np.ndarray, np.ndarray],
                                           tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f, h = model_h
    write_uff(tmp_path / "h.uff", MeasuredFRF(f, h))
    (tmp_path / "map.toml").write_text(text)
    err = _one_line_exit_2(capsys, ["ident", "frf", str(tmp_path / "h.uff"), "--dof-map", str(tmp_path / "map.toml"),
                                    "--csv", str(tmp_path / "h.csv")])
    assert "map.toml" in err and expected in err


@pytest.mark.parametrize("text,expected", [
    ("101:+X=payload.Tx,102:+X=payload.Tx", "payload.Tx mapped twice"),
    ("101:+X=payload.Tx,101:-X=payload.Ty", "channel 101:+X mapped twice"),
    ("101:+X=payload.TX", "expected payload.DOF or base.DOF"),
    ("101+X=payload.Tx", "expected NODE:DIR"),
    ("101:+X", "no such file"),
    ("101:+X=payload.Tx,junk", "expected CHANNEL=SIDE.DOF"),
])
def test_bad_inline_maps_are_one_line_errors(text: str, expected: str, model_h: tuple[np.ndarray, np.ndarray],
                                             tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f, h = model_h
    write_uff(tmp_path / "h.uff", MeasuredFRF(f, h))
    err = _one_line_exit_2(capsys, ["ident", "modal", str(tmp_path / "h.uff"), "--dof-map", text])
    assert "--dof-map" in err and expected in err


def _accelerance(f: np.ndarray, poles: list[tuple[float, float]], constants: list[float]) -> np.ndarray:
    """Accelerance from partial fractions with modal constants ``constants`` per pole."""
    s = 2j * np.pi * f
    h = np.zeros(f.size, complex)
    for (fn, z), a in zip(poles, constants, strict=True):
        wn = 2 * np.pi * fn
        lam = -z * wn + 1j * wn * np.sqrt(1 - z * z)
        r = a / (2j * lam.imag)
        h += s * s * (r / (s - lam) + np.conj(r) / (s - np.conj(lam)))
    return h


def test_channels_keep_node_direction_names_and_quantity(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A hammer test on a structure (three accelerometers, one of them upside down, one force): no
    isolator DOF, so outputs and modes carry the channel names; accelerance g/N kept and written back."""
    f = np.arange(5.0, 400.0, 0.5)
    poles = [(80.0, 0.01), (230.0, 0.015)]
    h = {10: _accelerance(f, poles, [1.0, 0.4]), 11: _accelerance(f, poles, [0.3, -1.0]),
         12: _accelerance(f, poles, [0.6, 0.6])}
    elements = [(10, 3, 30, 3, h[10]), (11, -3, 30, 3, -h[11]), (12, 3, 30, 3, h[12])]
    _write_frf_records(tmp_path / "acc.uff", f, elements, 12, 13, ("g", "N"))
    frf = read_uff(tmp_path / "acc.uff")
    assert frf.outputs == ("10:+Z", "11:+Z", "12:+Z") and frf.inputs == ("30:+Z",)
    assert frf.kind == "frf" and frf.quantity == "accelerance" and frf.units == ("g", "N")
    np.testing.assert_allclose(frf.matrix[:, 1, 0], h[11], rtol=1e-12)  # direction −3: sign flipped back
    write_uff(tmp_path / "back.uff", frf)
    back = read_uff(tmp_path / "back.uff")
    assert (back.outputs, back.quantity, back.units) == (frf.outputs, "accelerance", ("g", "N"))
    np.testing.assert_array_equal(back.matrix, frf.matrix)
    capsys.readouterr()
    assert main(["ident", "modal", str(tmp_path / "acc.uff"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frf"]["quantity"] == "accelerance" and out["frf"]["units"] == ["g", "N"]
    found = {m["dof"]: m["undamped_hz"] for m in out["modes"]}
    assert found.keys() == {"10:+Z", "11:+Z"}  # each mode labelled by its dominant channel
    assert found["10:+Z"] == pytest.approx(80.0, rel=1e-3) and found["11:+Z"] == pytest.approx(230.0, rel=1e-3)
    capsys.readouterr()
    assert main(["ident", "modal", str(tmp_path / "acc.uff"), "--plot", str(tmp_path / "plots")]) == 0
    assert "accelerance (g/N)" in capsys.readouterr().out
    for png in ("stabilization.png", "synthesis.png"):  # no DOF diagonal: the channels' elements are drawn
        assert (tmp_path / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    err = _one_line_exit_2(capsys, ["ident", "compare", str(tmp_path / "acc.uff")])
    assert "not isolator DOFs" in err and "--dof-map" in err


@pytest.mark.parametrize("types,quantity", [((12, 13), "accelerance"), ((11, 13), "mobility"), ((8, 9), "receptance"),
                                            ((8, 8), "transmissibility"), ((12, 8), ""), ((0, 0), "")])
def test_quantity_from_the_data_types(types: tuple[int, int], quantity: str, tmp_path: Path) -> None:
    f = np.linspace(1, 50, 60)
    _write_frf_records(tmp_path / "q.uff", f, [(7, 1, 8, 1, np.ones(f.size, complex))], *types)
    frf = read_uff(tmp_path / "q.uff")
    assert frf.quantity == quantity and frf.kind == ("transmissibility" if quantity == "transmissibility" else "frf")


def test_mixed_quantities_are_refused(tmp_path: Path) -> None:
    f = np.linspace(1, 50, 60)
    path = tmp_path / "mixed.uff"
    _write_frf_records(path, f, [(7, 1, 8, 1, np.ones(f.size, complex))], 12, 13)
    _write_frf_records(path, f, [(9, 1, 8, 1, np.ones(f.size, complex))], 11, 13)
    with pytest.raises(InputError, match=r"different quantities \(accelerance, mobility\)"):
        read_uff(path)


# --- time histories ---------------------------------------------------------------------------------

FS = 2000.0


def _write_time_histories(path: Path, channels: list[tuple[int, int, np.ndarray, int, str]],
                          dt: float = 1 / FS) -> None:
    """Function-type-1 records (node, direction, samples, specific data type, unit label) written by pyuff."""
    sets = [pyuff.prepare_58(binary=1, func_type=1, rsp_node=n, rsp_dir=d, ref_node=0, ref_dir=0, data=y,
                             x=np.arange(y.size) * dt, id1=f"channel {n}:{d}", rsp_ent_name="ch",
                             ref_ent_name="NONE", ord_data_type=4,
                             abscissa_spacing=1, abscissa_min=0.0, abscissa_inc=dt, abscissa_spec_data_type=17,
                             ordinate_spec_data_type=t, orddenom_spec_data_type=0, ordinate_axis_units_lab=u)
            for n, d, y, t, u in channels]
    pyuff.UFF(str(path)).write_sets(sets, mode="add")


@pytest.fixture(scope="module")
def shaker_test() -> tuple[np.ndarray, list[np.ndarray], list[tuple[np.ndarray, np.ndarray]]]:
    """Random force and three responses through known digital filters (and a little noise)."""
    rng = np.random.default_rng(11)
    n = 40_000
    force = rng.standard_normal(n)
    filters = [signal.butter(2, [80, 160], "bandpass", fs=FS), signal.butter(2, [300, 420], "bandpass", fs=FS),
               signal.cheby1(3, 1.0, 250, fs=FS)]
    resp = [signal.lfilter(b, a, force) + 1e-3 * rng.standard_normal(n) for b, a in filters]
    return force, resp, filters


def test_time_histories_give_welch_h1_against_the_reference(
        shaker_test: tuple[np.ndarray, list[np.ndarray], list[tuple[np.ndarray, np.ndarray]]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    force, resp, filters = shaker_test
    path = tmp_path / "th.uff"
    _write_time_histories(path, [(11, 3, resp[0], 12, "m/s2"), (9, 3, force, 13, "N"), (12, -3, -resp[1], 12, "m/s2"),
                                 (13, 3, resp[2], 12, "m/s2")])
    err = _one_line_exit_2(capsys, ["ident", "frf", str(path), "--csv", str(tmp_path / "x.csv")])
    assert "record 1 is function type 1 (time response)" in err and "needs a reference channel" in err
    frf = read_uff(path, reference="9:+Z", nperseg=1024)
    assert frf.outputs == ("11:+Z", "12:+Z", "13:+Z") and frf.inputs == ("9:+Z",)
    assert frf.method == "H1" and frf.quantity == "accelerance" and frf.units == ("m/s2", "N")
    # The same samples and window through scipy.signal: cross-spectra, H1 and coherence agree.
    kw = {"fs": FS, "window": "hann", "nperseg": 1024, "detrend": False}
    f, pff = signal.welch(force, **kw)
    sel = np.isin(f, frf.frequencies_hz)
    assert np.count_nonzero(sel) == frf.frequencies_hz.size == 511  # lines 2 … Nyquist
    for j, y in enumerate(resp):
        _, pfy = signal.csd(force, y, **kw)
        _, coh = signal.coherence(force, y, **kw)
        h1 = (pfy / pff)[sel]
        np.testing.assert_allclose(frf.matrix[:, j, 0], h1, rtol=1e-5, atol=1e-6 * np.abs(h1).max())
        assert frf.coherence is not None
        np.testing.assert_allclose(frf.coherence[:, j, 0], coh[sel], atol=1e-5)
        # and the filter's own response where the coherence is high (statistical error of H1)
        b, a = filters[j]
        _, truth = signal.freqz(b, a, worN=frf.frequencies_hz, fs=FS)
        good = coh[sel] > 0.99
        assert np.count_nonzero(good) > 50
        np.testing.assert_allclose(frf.matrix[good, j, 0], truth[good], rtol=0.05, atol=0.02 * np.abs(truth).max())
    # The command line: estimate, write the FRF and read it back.
    capsys.readouterr()
    assert main(["ident", "frf", str(path), "--reference", "9:+Z", "--nperseg", "1024",
                 "-o", str(tmp_path / "h.uff")]) == 0
    assert "accelerance (m/s2/N)" in capsys.readouterr().out
    back = read_uff(tmp_path / "h.uff")
    np.testing.assert_array_equal(back.matrix, frf.matrix)
    assert back.quantity == "accelerance" and back.outputs == frf.outputs
    # Random excitation: lines below the coherence threshold are masked (scipy's coherence decides), and
    # the coherence and mask come back from the UFF's function-type-6 records on the channel labels.
    strict = read_uff(path, reference="9:+Z", nperseg=1024, coherence_threshold=0.95)
    scipy_coh = np.stack([signal.coherence(force, y, fs=FS, window="hann", nperseg=1024, detrend=False)[1][sel]
                          for y in resp], axis=1)
    assert strict.coherence_threshold == 0.95 and strict.masked
    np.testing.assert_array_equal(strict.mask[:, :, 0], scipy_coh >= 0.95)
    np.testing.assert_allclose(back.coherence, frf.coherence, atol=1e-7)  # type: ignore[arg-type]
    np.testing.assert_array_equal(back.mask, frf.mask)


def test_time_histories_on_mapped_isolator_channels_give_a_transmissibility(
        shaker_test: tuple[np.ndarray, list[np.ndarray], list[tuple[np.ndarray, np.ndarray]]], tmp_path: Path) -> None:
    """Base accelerometer on node 201 (+X), payload ones on node 101 (X, and Z mounted upside down); the map
    names the reference; a force gauge channel that is no isolator DOF is left out of the matrix."""
    base, resp, filters = shaker_test
    path = tmp_path / "iso.uff"
    _write_time_histories(path, [(101, 1, resp[0], 12, "g"), (101, -3, -resp[1], 12, "g"), (201, 1, base, 12, "g"),
                                 (5, 3, resp[2], 13, "N")])
    (tmp_path / "map.toml").write_text('reference = "base.Tx"\n[payload]\nTx = "101:+X"\nTz = "101:+Z"\n'
                                       '[base]\nTx = "201:+X"\n')
    frf = read_uff(path, load_dof_map(str(tmp_path / "map.toml")), nperseg=1024)
    assert frf.outputs == ("Tx", "Tz") and frf.inputs == ("Tx",)
    assert frf.kind == "transmissibility" and frf.units == ("g", "g")
    kw = {"fs": FS, "window": "hann", "nperseg": 1024, "detrend": False}
    f, pbb = signal.welch(base, **kw)
    sel = np.isin(f, frf.frequencies_hz)
    _, pbz = signal.csd(base, resp[1], **kw)
    h = (pbz / pbb)[sel]
    np.testing.assert_allclose(frf.matrix[:, 1, 0], h, rtol=1e-5, atol=1e-6 * np.abs(h).max())


def test_the_same_channel_in_two_records_is_told_apart(
        shaker_test: tuple[np.ndarray, list[np.ndarray], list[tuple[np.ndarray, np.ndarray]]], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """As in the MPS export of pyuff's test data, whose records 1 and 4 are both node 1 +Z (nodes 1, 2, 3:
    under the node-1/node-2 convention they would be payload and base; ``--dof-map none`` reads names)."""
    force, resp, _ = shaker_test
    path = tmp_path / "dup.uff"
    _write_time_histories(path, [(1, 3, resp[0], 12, "m/s2"), (2, 3, force, 12, "m/s2"), (1, 3, resp[1], 12, "m/s2")])
    err = _one_line_exit_2(capsys, ["ident", "frf", str(path), "--reference", "2:+Z", "--csv", str(tmp_path / "c.csv")])
    assert "records 1 and 3 both give H Tz/Tz" in err and "--dof-map none" in err
    frf = read_uff(path, load_dof_map("none"), reference="2:+Z")
    assert frf.outputs == ("1:+Z@1", "1:+Z@3") and frf.inputs == ("2:+Z",)
    err = _one_line_exit_2(capsys, ["ident", "frf", str(path), "--dof-map", "none", "--reference", "1:+Z",
                                    "--csv", str(tmp_path / "c.csv")])
    assert "records 1 and 3 both hold channel 1:+Z" in err
    frf = read_uff(path, load_dof_map("none"), reference="1:+Z@3")
    assert frf.outputs == ("1:+Z@1", "2:+Z") and frf.inputs == ("1:+Z@3",)


@pytest.mark.parametrize("argv_tail,expected", [
    (["--reference", "4:+Z"], "no time history on channel 4:+Z"),
    (["--reference", "base.Tx"], "no time history on channel 2:+X (the reference); the file has 1:+Z, 2:+Z"),
    (["--reference", "base.Tx", "--dof-map", "none"], "base.Tx is not in the DOF map (none)"),
    (["--reference", "1:Q"], "--reference: expected NODE:DIR"),
    (["--reference", "2:+Z", "--nperseg", "4"], "--nperseg: 4 outside 8"),
])
def test_bad_reference_is_a_one_line_error(argv_tail: list[str], expected: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(2)
    path = tmp_path / "th.uff"
    _write_time_histories(path, [(1, 3, rng.standard_normal(512), 12, "g"), (2, 3, rng.standard_normal(512), 12, "g")])
    err = _one_line_exit_2(capsys, ["ident", "modal", str(path), *argv_tail])
    assert expected in err


def test_time_histories_on_different_grids_are_refused(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    path = tmp_path / "grids.uff"
    _write_time_histories(path, [(1, 3, rng.standard_normal(512), 12, "g")], dt=1e-3)
    _write_time_histories(path, [(2, 3, rng.standard_normal(512), 12, "g")], dt=2e-3)
    with pytest.raises(InputError, match="record 2: sampled at 0.002 s"):
        read_uff(path, reference="1:+Z")


VENDOR = Path(__file__).resolve().parent / "data"


@pytest.mark.parametrize("name,reference,expected", [
    ("binary8byte.uff", "1:0", "record 1 is the only time history: no response channel besides the reference"),
    ("time-history-not-all-columns-filled.uff", "0:0", "record 1: 13 samples, fewer than the 64"),
    ("dataset_milestone_in_header.uff", "1:+X", "record 1 holds 42 points where its header says 2508876 (truncated"),
])
def test_vendor_time_histories_with_a_reference_say_why_no_frf(name: str, reference: str, expected: str,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    err = _one_line_exit_2(capsys, ["ident", "modal", str(VENDOR / name), "--reference", reference])
    assert str(VENDOR / name) in err and expected in err


def test_vendor_time_history_excerpt_needs_a_reference(capsys: pytest.CaptureFixture[str]) -> None:
    err = _one_line_exit_2(capsys, ["ident", "modal", str(VENDOR / "dataset_milestone_in_header.uff")])
    assert "record 1 is function type 1 (time response)" in err and "needs a reference channel" in err


def test_vendor_frf_with_non_ascii_units_is_read() -> None:
    """An H1 export (function type 4, nodes 0, ordinate type 1 'general') with a non-ASCII unit label:
    read as a 1×1 FRF of unknown quantity, the numbers as printed in the file."""
    frf = read_uff(VENDOR / "non_ascii_header.uff")
    assert frf.outputs == ("0:0",) and frf.inputs == ("0:0",) and frf.kind == "frf" and frf.quantity == ""
    assert frf.units[0].startswith("(1/N)*(m/s") and frf.units[1] == ""
    np.testing.assert_allclose(frf.frequencies_hz, 0.195313 * np.arange(6), rtol=1e-5)
    np.testing.assert_allclose(frf.matrix[:3, 0, 0], [0.407994, -0.0599924 - 0.055326j, 0.025875 - 0.000230085j],
                               rtol=1e-5)


# --- size limits ------------------------------------------------------------------------------------

def test_file_over_the_size_limit_is_refused_before_reading(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "huge.uff"
    with open(path, "wb") as fh:  # sparse: no disk space used
        fh.truncate(MAX_FILE_BYTES + 1)
    err = _one_line_exit_2(capsys, ["ident", "modal", str(path)])
    assert str(path) in err and f"UFF file size limit of {MAX_FILE_BYTES} bytes" in err


def test_too_many_records_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "many.uff"
    path.write_bytes(b"    -1\n    58\n    -1\n" * (MAX_RECORDS + 1))
    err = _one_line_exit_2(capsys, ["ident", "modal", str(path)])
    assert str(path) in err and f"more than {MAX_RECORDS} records" in err


@pytest.mark.parametrize("kind,breaks", [(b"58", b"\n"), (b"58b", b"\r"), (b"58", b"\r\n")])
def test_too_many_lines_in_a_record_are_refused(kind: bytes, breaks: bytes, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """ASCII or binary (pyuff splits binary records into lines too): \n, \r and \r\n are one break each."""
    path = tmp_path / "lines.uff"
    path.write_bytes(b"    -1\n    " + kind + b"\n" + breaks * MAX_LINES_PER_RECORD + b"    -1\n")
    err = _one_line_exit_2(capsys, ["ident", "modal", str(path)])
    assert str(path) in err and "record 1 has" in err and f"limit of {MAX_LINES_PER_RECORD} lines" in err


def test_too_many_points_claimed_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "points.uff"
    f = np.linspace(1, 10, 10)
    _write_frf_records(path, f, [(1, 1, 2, 1, np.ones(10, complex))], 0, 0)
    raw = path.read_bytes().split(b"\n")
    raw[8] = raw[8][:10] + b"%10i" % (MAX_POINTS_PER_RECORD + 1) + raw[8][20:]  # record 7: num_pts (I10)
    path.write_bytes(b"\n".join(raw))
    err = _one_line_exit_2(capsys, ["ident", "modal", str(path)])
    assert f"record 1 claims {MAX_POINTS_PER_RECORD + 1} points" in err and f"limit of {MAX_POINTS_PER_RECORD}" in err
