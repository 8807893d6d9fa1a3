"""FRF exchange: UFF dataset 58 (via pyuff) and CSV.

Convention: response node 1 is the payload, reference node 2 the base, directions 1–6 are
Tx Ty Tz Rx Ry Rz (a negative direction flips the sign).  Function type 5 (transmissibility) is
written for transmissibilities and 4 (FRF) otherwise; both are read.  A type-4 dataset between the payload
and base nodes is read as a transmissibility (what pyuff, which cannot write type 5, and other tools
produce) unless its ordinate and denominator specific data types are known and differ.  Ordinates are complex double
(ordinate data type 6); abscissa in Hz.
"""

from __future__ import annotations

import csv
import tempfile
from pathlib import Path

import numpy as np
import pyuff

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.types import MeasuredFRF

PAYLOAD_NODE = 1
BASE_NODE = 2
FUNC_FRF = 4
FUNC_TRANSMISSIBILITY = 5
FUNC_COHERENCE = 6
FUNCTION_TYPES = {0: "general", 1: "time response", 2: "auto-spectrum", 3: "cross-spectrum", 4: "FRF",
                  5: "transmissibility", 6: "coherence", 7: "auto-correlation", 8: "cross-correlation",
                  9: "power spectral density", 10: "energy spectral density", 11: "probability density",
                  12: "spectrum", 13: "cumulative frequency distribution", 14: "peaks valley",
                  15: "stress/cycles", 16: "strain/cycles", 17: "orbit", 18: "mode indicator function",
                  19: "force pattern", 20: "partial power", 21: "partial coherence", 22: "eigenvalue",
                  23: "eigenvector", 24: "shock response spectrum", 25: "finite impulse response filter",
                  26: "multiple coherence", 27: "order function"}


def write_uff(path: str | Path, frf: MeasuredFRF, binary: bool = True) -> None:
    """Write every element of ``frf`` as one dataset 58 (binary 58b by default: lossless).

    With coherence (random excitation) every line is written, followed by one function type 6
    (coherence) dataset per element, real, the same nodes and directions; its id3 holds the masking
    threshold (``coherence threshold 0.8``), from which :func:`read_uff` restores the mask.  Without
    coherence, masked lines (a sine run's lines that a lost stretch took) are left out.
    """
    path = Path(path)
    if frf.coherence is None and frf.masked:
        frf = frf.kept_lines()
    f = frf.frequencies_hz
    func = FUNC_TRANSMISSIBILITY if frf.kind == "transmissibility" else FUNC_FRF
    sets = []
    for o, out in enumerate(frf.outputs):
        for i, inp in enumerate(frf.inputs):
            ds = {"type": 58, "binary": 1 if binary else 0, "func_type": func,
                  "rsp_node": PAYLOAD_NODE, "rsp_dir": DOF_NAMES.index(out) + 1, "rsp_ent_name": "payload",
                  "ref_node": BASE_NODE, "ref_dir": DOF_NAMES.index(inp) + 1, "ref_ent_name": "base",
                  "id1": f"isobench {frf.method or 'measured'} H {out}/{inp}",
                  "id2": f"reference {frf.reference}", "ord_data_type": 6,
                  "data": np.ascontiguousarray(frf.matrix[:, o, i]), "x": np.ascontiguousarray(f),
                  "abscissa_spacing": 0,  # abscissa stored explicitly: exact "abscissa_spec_data_type": 18,
                  "ordinate_spec_data_type": 0, "orddenom_spec_data_type": 0}
            sets.append(ds)
    if frf.coherence is not None:
        thr = frf.coherence_threshold
        for o, out in enumerate(frf.outputs):
            for i, inp in enumerate(frf.inputs):
                sets.append({"type": 58, "binary": 1 if binary else 0, "func_type": FUNC_COHERENCE,
                             "rsp_node": PAYLOAD_NODE, "rsp_dir": DOF_NAMES.index(out) + 1, "rsp_ent_name": "payload",
                             "ref_node": BASE_NODE, "ref_dir": DOF_NAMES.index(inp) + 1, "ref_ent_name": "base",
                             "id1": f"isobench {frf.method or 'measured'} coherence {out}/{inp}",
                             "id2": f"reference {frf.reference}",
                             "id3": "" if thr is None else f"coherence threshold {thr!r}", "ord_data_type": 4,
                             "data": np.ascontiguousarray(np.nan_to_num(frf.coherence[:, o, i]), float),
                             "x": np.ascontiguousarray(f), "abscissa_spacing": 0,
                             "ordinate_spec_data_type": 0, "orddenom_spec_data_type": 0})
    # pyuff's writer only accepts function types 0–4, 6, 9: write type 4 and patch record 6's first
    # field (function type, I5) for transmissibilities.
    with tempfile.TemporaryDirectory() as tmp, open(path, "wb") as out_fh:
        tmp_path = str(Path(tmp) / "set.uff")
        for ds in sets:
            Path(tmp_path).unlink(missing_ok=True)
            own = ds["func_type"] == FUNC_COHERENCE
            pyuff.UFF(tmp_path).write_sets(ds if own else dict(ds, func_type=FUNC_FRF), mode="add")
            raw = Path(tmp_path).read_bytes()
            if func != FUNC_FRF and not own:
                pos = 0
                for _ in range(7):  # "-1", "58[b]", id1…id5 → record 6 is line 8
                    pos = raw.index(b"\n", pos) + 1
                raw = raw[:pos] + b"%5i" % func + raw[pos + 5:]
            out_fh.write(raw)


def read_uff(path: str | Path) -> MeasuredFRF:
    """Read the dataset-58 FRFs (function type 4 or 5) between node 1 (payload) and node 2 (base).

    Raises
    ------
    InputError
        No matching dataset, or datasets on different frequency axes.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such UFF file")
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # pyuff raises many kinds on malformed input
        raise InputError(f"{path}: not a readable UFF file ({exc.__class__.__name__})") from exc
    if isinstance(sets, dict):
        sets = [sets]
    entries: dict[tuple[int, int], np.ndarray] = {}
    freqs = None
    kinds = set()
    quantities: set[tuple[int, int]] = set()
    skipped: list[str] = []
    coherence: dict[tuple[int, int], np.ndarray] = {}
    threshold: float | None = None
    for k, ds in enumerate(sets, start=1):
        func = int(ds.get("func_type", 0) or 0) if ds.get("type") == 58 else None
        if func == FUNC_COHERENCE:
            try:
                nodes = (int(ds["rsp_node"]), int(ds["ref_node"]))
                rd, fd = int(ds["rsp_dir"]), int(ds["ref_dir"])
                values = np.asarray(ds["data"], complex).real
            except (KeyError, TypeError, ValueError):
                skipped.append(f"record {k} is a coherence record without nodes, directions or data")
                continue
            if nodes == (PAYLOAD_NODE, BASE_NODE) and 1 <= abs(rd) <= 6 and 1 <= abs(fd) <= 6:
                coherence[(abs(rd) - 1, abs(fd) - 1)] = values
                words = str(ds.get("id3", "")).split()
                if words[:2] == ["coherence", "threshold"] and len(words) == 3:
                    try:
                        threshold = float(words[2])
                    except ValueError:
                        threshold = None
            continue
        if func not in (FUNC_FRF, FUNC_TRANSMISSIBILITY):
            skipped.append(f"record {k} is dataset {ds.get('type')}" if func is None else
                           f"record {k} is function type {func} ({FUNCTION_TYPES.get(func, 'unknown')})")
            continue
        if int(ds["rsp_node"]) != PAYLOAD_NODE or int(ds["ref_node"]) != BASE_NODE:
            skipped.append(f"record {k} is between nodes {ds['rsp_node']} and {ds['ref_node']}")
            continue
        rd, fd = int(ds["rsp_dir"]), int(ds["ref_dir"])
        if not (1 <= abs(rd) <= 6 and 1 <= abs(fd) <= 6):
            raise InputError(f"{path}: dataset 58 direction {rd}/{fd} outside 1–6")
        x = np.asarray(ds["x"], float)
        if freqs is None:
            freqs = x
        elif x.shape != freqs.shape or not np.allclose(x, freqs, rtol=1e-9):
            raise InputError(f"{path}: dataset 58 {rd}/{fd} is on a different frequency axis")
        entries[(abs(rd) - 1, abs(fd) - 1)] = np.asarray(ds["data"], complex) * np.sign(rd) * np.sign(fd)
        kinds.add(int(ds["func_type"]))
        quantities.add((int(ds.get("ordinate_spec_data_type", 0) or 0),
                        int(ds.get("orddenom_spec_data_type", 0) or 0)))
    if not entries or freqs is None:
        why = f": {skipped[0]}" + (f" (and {len(skipped) - 1} more)" if len(skipped) > 1 else "") if skipped else ""
        raise InputError(f"{path}: no dataset 58 FRF (function type 4 or 5) between node 1 (payload) and "
                         f"node 2 (base){why}")
    outs = sorted({k[0] for k in entries})
    ins = sorted({k[1] for k in entries})
    h = np.full((freqs.size, len(outs), len(ins)), np.nan + 0j)
    for (o, i), d in entries.items():
        h[:, outs.index(o), ins.index(i)] = d
    if np.isnan(h.real).any():
        raise InputError(f"{path}: the FRF matrix is incomplete (some response/reference pairs missing)")
    kind = "transmissibility" if kinds == {FUNC_TRANSMISSIBILITY} or _same_quantity(quantities) else "frf"
    coh = None
    if coherence and all(k in coherence and coherence[k].shape == freqs.shape for k in entries):
        coh = np.empty(h.shape)
        for (o, i) in entries:
            coh[:, outs.index(o), ins.index(i)] = coherence[(o, i)]
    valid = None
    if coh is not None and threshold is not None and 0 < threshold < 1:
        valid = coh >= threshold
    else:
        threshold = None
    return MeasuredFRF(freqs, h, tuple(DOF_NAMES[o] for o in outs), tuple(DOF_NAMES[i] for i in ins),
                       coherence=coh, kind=kind, method="uff", valid=valid, coherence_threshold=threshold)


def _same_quantity(quantities: set[tuple[int, int]]) -> bool:
    """Type-4 FRFs between payload (node 1) and base (node 2) are transmissibilities unless their
    ordinate and denominator specific data types are both known (non-zero) and differ (e.g. 12
    acceleration over 13 excitation force: an accelerance)."""
    return all(o == 0 or d == 0 or o == d for o, d in quantities)


def write_csv(path: str | Path, frf: MeasuredFRF) -> None:
    """CSV: ``frequency_hz`` then ``H_<out>_<in>_re`` and ``_im`` columns for every element.

    With coherence, ``coh_<out>_<in>`` (γ²) and ``kept_<out>_<in>`` (1 kept, 0 masked) columns follow;
    without it, masked lines are left out.
    """
    if frf.coherence is None and frf.masked:
        frf = frf.kept_lines()
    header = ["frequency_hz"]
    cols = [frf.frequencies_hz]
    for o, out in enumerate(frf.outputs):
        for i, inp in enumerate(frf.inputs):
            header += [f"H_{out}_{inp}_re", f"H_{out}_{inp}_im"]
            cols += [frf.matrix[:, o, i].real, frf.matrix[:, o, i].imag]
    if frf.coherence is not None:
        for o, out in enumerate(frf.outputs):
            for i, inp in enumerate(frf.inputs):
                header += [f"coh_{out}_{inp}", f"kept_{out}_{inp}"]
                cols += [frf.coherence[:, o, i], frf.mask[:, o, i].astype(float)]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in np.column_stack(cols):
            w.writerow([repr(float(v)) for v in row])
