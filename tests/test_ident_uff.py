"""UFF dataset 58 exchange (pyuff) and CSV export."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import pyuff

from ident.errors import InputError
from ident.identification.frf.types import MeasuredFRF
from ident.identification.uff import read_uff, write_csv, write_uff
from ident.model.formulation import system_matrices
from ident.model.isolator_file import IsolatorSpec
from ident.model.transmissibility import transmissibility_response


@pytest.fixture(scope="module")
def frf(paper_spec: IsolatorSpec) -> MeasuredFRF:
    sm = system_matrices(paper_spec.isolator)
    f = np.logspace(-0.5, 2, 120)
    return MeasuredFRF(f, transmissibility_response(sm, f).matrix, method="swept-sine")


def test_written_file_reads_back_identically(frf: MeasuredFRF, tmp_path: Path) -> None:
    path = tmp_path / "h.uff"
    write_uff(path, frf)
    back = read_uff(path)
    assert np.array_equal(back.frequencies_hz, frf.frequencies_hz)
    assert np.array_equal(back.matrix, frf.matrix)
    assert back.outputs == frf.outputs and back.inputs == frf.inputs
    assert back.kind == "transmissibility"
    # Every dataset is a type-58 transmissibility (function type 5) from node 2 (base) to node 1 (payload).
    sets = pyuff.UFF(str(path)).read_sets()
    assert len(sets) == 36
    assert {(s["func_type"], s["rsp_node"], s["ref_node"]) for s in sets} == {(5, 1, 2)}
    assert sorted({(s["rsp_dir"], s["ref_dir"]) for s in sets}) == [(o, i) for o in range(1, 7) for i in range(1, 7)]


def test_ascii_file_reads_back_to_print_precision(frf: MeasuredFRF, tmp_path: Path) -> None:
    path = tmp_path / "h_ascii.uff"
    write_uff(path, frf, binary=False)
    back = read_uff(path)
    np.testing.assert_allclose(back.matrix, frf.matrix, rtol=1e-9, atol=1e-12)


def test_file_written_by_pyuff_directly_is_read(tmp_path: Path) -> None:
    """An FRF (function type 4) subset written with pyuff's own writer; a negative direction flips sign."""
    path = tmp_path / "other.uff"
    f = np.linspace(1.0, 50.0, 50)
    rng = np.random.default_rng(0)
    d11 = rng.standard_normal(50) + 1j * rng.standard_normal(50)
    d13 = rng.standard_normal(50) + 1j * rng.standard_normal(50)
    sets = []
    for rsp_dir, data in ((1, d11), (-3, d13)):
        sets.append(pyuff.prepare_58(
            binary=0, func_type=4, rsp_node=1, rsp_dir=rsp_dir, ref_node=2, ref_dir=1, data=data, x=f,
            id1="other tool", rsp_ent_name="payload", ref_ent_name="base", abscissa_spacing=1,
            abscissa_spec_data_type=18, ordinate_spec_data_type=12, orddenom_spec_data_type=13))
    # An unrelated dataset (node 7) must be ignored.
    sets.append(pyuff.prepare_58(
        binary=0, func_type=4, rsp_node=7, rsp_dir=1, ref_node=2, ref_dir=1, data=d11, x=f, id1="x",
        rsp_ent_name="x", ref_ent_name="x", abscissa_spacing=1, abscissa_spec_data_type=18,
        ordinate_spec_data_type=12, orddenom_spec_data_type=13))
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    back = read_uff(path)
    assert back.kind == "frf"
    assert back.outputs == ("Tx", "Tz") and back.inputs == ("Tx",)
    np.testing.assert_allclose(back.frequencies_hz, f, rtol=1e-6)
    np.testing.assert_allclose(back.matrix[:, 0, 0], d11, rtol=1e-9)
    np.testing.assert_allclose(back.matrix[:, 1, 0], -d13, rtol=1e-9)


def test_unreadable_and_foreign_files_are_one_line_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.uff"
    bad.write_text("this is not a universal file\n")
    with pytest.raises(InputError) as exc:
        read_uff(bad)
    assert str(bad) in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(InputError, match="no such UFF file"):
        read_uff(tmp_path / "absent.uff")


def test_csv_export(frf: MeasuredFRF, tmp_path: Path) -> None:
    path = tmp_path / "h.csv"
    write_csv(path, frf)
    with open(path) as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:3] == ["frequency_hz", "H_Tx_Tx_re", "H_Tx_Tx_im"]
    assert len(rows) == frf.frequencies_hz.size + 1 and len(rows[0]) == 1 + 72
    data = np.array(rows[1:], float)
    col = rows[0].index("H_Rx_Ty_im")
    np.testing.assert_array_equal(data[:, col], frf.matrix[:, 3, 1].imag)
