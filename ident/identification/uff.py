"""FRF exchange: UFF dataset 58 (via pyuff) and CSV.

Reading
    FRF records (function type 4 or 5), or time histories (function type 1) from which H1 FRFs are
    estimated against a chosen reference channel (:mod:`~ident.identification.frf.channels`, the
    project's Welch estimator).  Channels are (node, direction) pairs mapped onto isolator DOFs by a
    :class:`~ident.identification.uff_channels.DofMap` (default: node 1 the payload, node 2 the base,
    directions 1–6 Tx … Rz; a negative direction flips the sign).  When some element runs from a
    payload DOF to a base DOF, the matrix holds those elements with DOF names (others are skipped);
    otherwise every element is kept, labelled ``side.DOF`` where mapped and ``NODE:±AXIS`` elsewhere.
    Sizes are bounded before pyuff parses (:mod:`~ident.identification.uff_limits`).
Quantity
    Function type 5, or the same ordinate and denominator specific data type: a transmissibility;
    acceleration, velocity or displacement over force: an accelerance, mobility or receptance.  A type-4
    element from a payload DOF to a base DOF is a transmissibility unless both types are known and
    differ (pyuff cannot write type 5, so that is what other tools write).  Kept with the unit labels
    in :class:`MeasuredFRF` and written back.
Writing
    One dataset 58 per element: type 5 for transmissibilities and 4 otherwise, response node 1 and
    reference node 2 for DOF names, the node and direction of a channel label otherwise.  Ordinates are
    complex double (ordinate data type 6); abscissa in Hz.
"""

from __future__ import annotations

import csv
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyuff

from ident.dof import DOF_NAMES
from ident.errors import InputError
from ident.identification.frf.channels import channel_h1
from ident.identification.frf.types import MeasuredFRF
from ident.identification.frf.welch import DEFAULT_COHERENCE_THRESHOLD
from ident.identification.uff_channels import (
    BASE_NODE,
    PAYLOAD_NODE,
    Channel,
    DofMap,
    Target,
    parse_channel,
    parse_target,
)
from ident.identification.uff_limits import check_points, scan_records
from ident.linalg import ComplexArray, FloatArray

FUNC_TIME = 1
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
#: UFF specific data types: 8 displacement, 11 velocity, 12 acceleration, 9 reaction / 13 excitation force.
FORCE_TYPES = (9, 13)
MOTION_QUANTITY = {12: "accelerance", 11: "mobility", 8: "receptance"}
QUANTITY_TYPES = {"accelerance": (12, 13), "mobility": (11, 13), "receptance": (8, 13)}
#: Specific data types that say nothing about the quantity (0 unknown, 1 general).
UNKNOWN_TYPES = (0, 1)
#: Fewest samples per time history for a Welch estimate, and the default segment cap.
MIN_TIME_SAMPLES = 64
DEFAULT_MAX_NPERSEG = 4096


@dataclass(frozen=True)
class _Element:
    """One FRF element read or estimated from the file (data in the records' own directions)."""

    response: Channel
    reference: Channel
    x: FloatArray
    data: ComplexArray
    coherence: FloatArray | None
    func: int
    types: tuple[int, int]
    units: tuple[str, str]
    record: int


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
    ord_type, den_type = QUANTITY_TYPES.get(frf.quantity, (0, 0))
    sets = []
    for o, out in enumerate(frf.outputs):
        rsp = _label_channel(out, "payload")
        for i, inp in enumerate(frf.inputs):
            ref = _label_channel(inp, "base")
            ds = {"type": 58, "binary": 1 if binary else 0, "func_type": func,
                  "rsp_node": rsp.node, "rsp_dir": rsp.direction,
                  "rsp_ent_name": "payload" if out in DOF_NAMES else out[:10],
                  "ref_node": ref.node, "ref_dir": ref.direction,
                  "ref_ent_name": "base" if inp in DOF_NAMES else inp[:10],
                  "id1": f"isobench {frf.method or 'measured'} H {out}/{inp}",
                  "id2": f"reference {frf.reference}", "ord_data_type": 6,
                  "data": np.ascontiguousarray(frf.matrix[:, o, i]), "x": np.ascontiguousarray(f),
                  "abscissa_spacing": 0,  # abscissa stored explicitly: exact "abscissa_spec_data_type": 18,
                  "ordinate_spec_data_type": ord_type, "orddenom_spec_data_type": den_type,
                  "ordinate_axis_units_lab": frf.units[0] or "NONE", "orddenom_axis_units_lab": frf.units[1] or "NONE"}
            sets.append(ds)
    if frf.coherence is not None:
        thr = frf.coherence_threshold
        for o, out in enumerate(frf.outputs):
            rsp = _label_channel(out, "payload")
            for i, inp in enumerate(frf.inputs):
                ref = _label_channel(inp, "base")
                sets.append({"type": 58, "binary": 1 if binary else 0, "func_type": FUNC_COHERENCE,
                             "rsp_node": rsp.node, "rsp_dir": rsp.direction,
                             "rsp_ent_name": "payload" if out in DOF_NAMES else out[:10],
                             "ref_node": ref.node, "ref_dir": ref.direction,
                             "ref_ent_name": "base" if inp in DOF_NAMES else inp[:10],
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


def _label_channel(label: str, side: str) -> Channel:
    """Node and direction to write for an output (``side`` payload) or input (base) label."""
    if label in DOF_NAMES:
        return Channel(PAYLOAD_NODE if side == "payload" else BASE_NODE, DOF_NAMES.index(label) + 1)
    if label.startswith(("payload.", "base.")):
        t = parse_target(label)
        return Channel(PAYLOAD_NODE if t.side == "payload" else BASE_NODE, DOF_NAMES.index(t.dof) + 1)
    try:
        ch = parse_channel(label)
    except InputError:
        raise InputError(f"UFF: channel {label!r} is neither a DOF nor NODE:DIR; cannot write it") from None
    return Channel(ch.node, ch.direction)


def read_uff(path: str | Path, dof_map: DofMap | None = None, reference: str | None = None, *,
             nperseg: int | None = None, overlap: float = 0.5, window: str = "hann",
             coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD) -> MeasuredFRF:
    """Read the FRF matrix of a UFF file: its dataset-58 FRFs, or H1 estimated from its time histories.

    Parameters
    ----------
    path
        UFF file.
    dof_map
        Channels → isolator DOFs; default node 1 payload, node 2 base, directions 1–6 Tx … Rz.
    reference
        Reference channel for time histories (``NODE:DIR[@RECORD]`` or a mapped ``side.DOF``; default
        the map's ``reference``).  Given (or in the map): FRFs are estimated from the function-type-1
        records; otherwise the function-type-4/5 records are read.
    nperseg, overlap, window
        Welch parameters for time histories; ``nperseg`` default the largest power of two ≤ n/8 (at most
        4096).
    coherence_threshold
        γ² below which the H1 of time histories is masked (FRF records carry their own threshold in
        their coherence records, if any).

    Returns
    -------
    MeasuredFRF
        (n_freq, n_out, n_in); ``quantity`` and ``units`` from the records' data types and unit labels;
        coherence for time histories.

    Raises
    ------
    InputError
        One line naming the file (and the record): unreadable, over a size limit, nothing to read, or
        records that do not fit one matrix.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such UFF file")
    dmap = dof_map if dof_map is not None else DofMap.convention()
    extents = scan_records(path)
    try:
        uff = pyuff.UFF(str(path))
        types = [int(t) for t in uff.get_set_types()]
    except Exception as exc:  # pyuff raises bare Exceptions
        raise InputError(f"{path}: not a readable UFF file ({exc.__class__.__name__})") from exc
    if len(types) != len(extents):
        raise InputError(f"{path}: not a readable UFF file (record delimiters do not pair up)")
    headers: dict[int, dict[str, Any]] = {}
    skipped: list[str] = []
    for k, t in enumerate(types, start=1):
        if t != 58:
            skipped.append(f"record {k} is dataset {t}")
            continue
        header = _read_record(uff, path, k, header_only=True)
        check_points(path, k, extents[k - 1], header)
        headers[k] = header
    frf_records = [k for k, h in headers.items() if _func(h) in (FUNC_FRF, FUNC_TRANSMISSIBILITY)]
    coh_records = [k for k, h in headers.items() if _func(h) == FUNC_COHERENCE]
    time_records = [k for k, h in headers.items() if _func(h) == FUNC_TIME]
    skipped += [f"record {k} is function type {_func(h)} ({FUNCTION_TYPES.get(_func(h), 'unknown')})"
                for k, h in headers.items() if k not in frf_records and k not in coh_records]
    # The map's reference applies to a file of time histories; --reference always selects them.
    ref_spec = reference if reference is not None else (dmap.reference if not frf_records else None)
    if ref_spec is not None:
        if not time_records:
            raise InputError(f"{path}: a reference channel was given but no record is a time history "
                             f"(function type 1){_why(skipped)}")
        elements = _time_history_elements(path, uff, headers, time_records, ref_spec, dmap, nperseg, overlap, window)
        threshold: float | None = coherence_threshold
        method = "H1"
    else:
        if not frf_records:
            if time_records:
                raise InputError(f"{path}: record {time_records[0]} is function type 1 (time response): "
                                 "estimating FRFs from time histories needs a reference channel "
                                 "(--reference NODE:DIR, or reference in the DOF map)")
            raise InputError(f"{path}: no dataset 58 FRF (function type 4 or 5){_why(skipped)}")
        elements = [_frf_element(path, k, headers[k], _read_record(uff, path, k)) for k in frf_records]
        threshold = _attach_coherence(path, uff, headers, coh_records, elements)
        method = "uff"
    return _assemble(path, elements, dmap, method, threshold)


def _attach_coherence(path: Path, uff: pyuff.UFF, headers: dict[int, dict[str, Any]], records: list[int],
                      elements: list[_Element]) -> float | None:
    """Give each FRF element the coherence record (function type 6) of the same channels, in place.

    Returns the masking threshold written in the coherence records' id3 (``coherence threshold G``),
    None when there is none or it is not a number in (0, 1).  Coherence that does not match an
    element's channels and abscissa is ignored; the FRF is then read without it.
    """
    threshold: float | None = None
    by_pair: dict[tuple[int, int, int, int], tuple[FloatArray, FloatArray]] = {}
    for k in records:
        h = headers[k]
        r = _channel(path, k, h.get("rsp_node"), h.get("rsp_dir"), "response")
        f = _channel(path, k, h.get("ref_node"), h.get("ref_dir"), "reference")
        ds = _read_record(uff, path, k)
        values = np.asarray(ds.get("data"), complex).real
        _check_count(path, k, h, values.size)
        by_pair[(r.node, r.axis, f.node, f.axis)] = (np.asarray(ds.get("x"), float),
                                                     np.where(np.isfinite(values), values, np.nan))
        words = str(h.get("id3", "")).split()
        if words[:2] == ["coherence", "threshold"] and len(words) == 3:
            try:
                value = float(words[2])
            except ValueError:
                continue
            threshold = value if np.isfinite(value) and 0 < value < 1 else None
    for i, e in enumerate(elements):
        hit = by_pair.get((e.response.node, e.response.axis, e.reference.node, e.reference.axis))
        if hit is not None and hit[0].shape == e.x.shape and np.allclose(hit[0], e.x, rtol=1e-9):
            elements[i] = replace(e, coherence=hit[1])
    return threshold


def _why(skipped: list[str]) -> str:
    if not skipped:
        return ""
    return f": {skipped[0]}" + (f" (and {len(skipped) - 1} more)" if len(skipped) > 1 else "")


def _func(header: dict[str, Any]) -> int:
    return _as_int(header.get("func_type"))


def _as_int(value: Any) -> int:
    try:
        return int(value or 0)
    except (TypeError, ValueError):
        return -1


def _read_record(uff: pyuff.UFF, path: Path, k: int, header_only: bool = False) -> dict[str, Any]:
    """pyuff's parse of record ``k`` (1-based); a failure names the record."""
    try:
        ds = uff.read_sets(k - 1, header_only=header_only)
    except Exception as exc:  # pyuff raises bare Exceptions with its own text
        why = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        raise InputError(f"{path}: record {k} (dataset 58): pyuff cannot read its "
                         f"{'header' if header_only else 'data'} ({why})") from exc
    if not isinstance(ds, dict):
        raise InputError(f"{path}: record {k}: pyuff returned no dataset")
    return ds


def _units(header: dict[str, Any], key: str) -> str:
    lab = str(header.get(key, "") or "").strip()
    return "" if lab.upper() == "NONE" else lab


def _channel(path: Path, k: int, node: Any, direction: Any, which: str) -> Channel:
    n, d = _as_int(node), _as_int(direction)
    if not -6 <= d <= 6 or n < 0:
        raise InputError(f"{path}: record {k}: {which} node {node} direction {direction} (direction outside −6…6)")
    return Channel(n, d)


def _check_count(path: Path, k: int, header: dict[str, Any], held: int) -> None:
    """The record holds as many points as its header says (else it is truncated or damaged)."""
    claimed = _as_int(header.get("num_pts"))
    if claimed != held:
        raise InputError(f"{path}: record {k} holds {held} points where its header says {claimed} "
                         "(truncated or damaged)")


def _frf_element(path: Path, k: int, header: dict[str, Any], ds: dict[str, Any]) -> _Element:
    x = np.asarray(ds.get("x"), float)
    data = np.asarray(ds.get("data"), complex)
    if x.ndim != 1 or x.shape != data.shape or x.size == 0:
        raise InputError(f"{path}: record {k}: abscissa and data do not match ({x.shape} and {data.shape})")
    _check_count(path, k, header, data.size)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(data))):
        raise InputError(f"{path}: record {k}: non-finite frequency or FRF value")
    return _Element(_channel(path, k, header.get("rsp_node"), header.get("rsp_dir"), "response"),
                    _channel(path, k, header.get("ref_node"), header.get("ref_dir"), "reference"),
                    x, data, None, _func(header),
                    (_as_int(header.get("ordinate_spec_data_type")), _as_int(header.get("orddenom_spec_data_type"))),
                    (_units(header, "ordinate_axis_units_lab"), _units(header, "orddenom_axis_units_lab")), k)


def _time_history_elements(path: Path, uff: pyuff.UFF, headers: dict[int, dict[str, Any]], records: list[int],
                           ref_spec: str, dmap: DofMap, nperseg: int | None, overlap: float,
                           window: str) -> list[_Element]:
    """H1 of every time history against the reference one."""
    chans = {k: _channel(path, k, headers[k].get("rsp_node"), headers[k].get("rsp_dir"), "channel") for k in records}
    seen: dict[tuple[int, int], list[int]] = {}
    for k, ch in chans.items():
        seen.setdefault((ch.node, ch.axis), []).append(k)
    for ks in seen.values():  # the same channel in several records: tell them apart by record
        if len(ks) > 1:
            for k in ks:
                chans[k] = Channel(chans[k].node, chans[k].direction, k)
    ref_k = _reference_record(path, ref_spec, chans, dmap)
    series: dict[int, FloatArray] = {}
    dt = t0 = None
    for k in records:
        h = headers[k]
        if _as_int(h.get("ord_data_type")) in (5, 6):
            raise InputError(f"{path}: record {k}: complex time history (ordinate data type {h.get('ord_data_type')})")
        if _as_int(h.get("abscissa_spacing")) != 1:
            raise InputError(f"{path}: record {k}: unevenly sampled time history (abscissa spacing 0)")
        inc, start = float(h.get("abscissa_inc", 0) or 0), float(h.get("abscissa_min", 0) or 0)
        if not (np.isfinite(inc) and inc > 0 and np.isfinite(start)):
            raise InputError(f"{path}: record {k}: sample interval {h.get('abscissa_inc')!r} s "
                             "is not a positive number")
        if dt is None:
            dt, t0 = inc, start
        elif abs(inc / dt - 1) > 1e-9 or abs(start - t0) > 0.5 * dt:  # type: ignore[operator]
            raise InputError(f"{path}: record {k}: sampled at {inc:g} s from {start:g} s, record {records[0]} "
                             f"at {dt:g} s from {t0:g} s (time histories must share one sample grid)")
        data = np.asarray(_read_record(uff, path, k).get("data"), float)
        _check_count(path, k, h, data.size)
        if data.ndim != 1 or not np.all(np.isfinite(data)):
            raise InputError(f"{path}: record {k}: non-finite sample in the time history")
        if data.size < MIN_TIME_SAMPLES:
            raise InputError(f"{path}: record {k}: {data.size} samples, fewer than the {MIN_TIME_SAMPLES} "
                             "a Welch FRF estimate needs")
        series[k] = data
    if len(records) < 2:
        raise InputError(f"{path}: record {ref_k} is the only time history: no response channel besides the reference")
    n = {v.size for v in series.values()}
    if len(n) != 1:
        raise InputError(f"{path}: time histories of different lengths ({', '.join(str(v) for v in sorted(n))} "
                         "samples); they must share one sample grid")
    n_samples = n.pop()
    seg = nperseg if nperseg is not None else min(DEFAULT_MAX_NPERSEG, 2 ** int(np.log2(max(n_samples // 8, 8))))
    if not 8 <= seg <= n_samples:
        raise InputError(f"--nperseg: {seg} outside 8…{n_samples} (the time histories' length)")
    assert dt is not None
    resp = [k for k in records if k != ref_k]
    est = channel_h1(series[ref_k], np.column_stack([series[k] for k in resp]), 1.0 / dt, nperseg=seg,
                     overlap=overlap, window=window)
    ref_h = headers[ref_k]
    out = []
    for j, k in enumerate(resp):
        h = headers[k]
        out.append(_Element(chans[k], chans[ref_k], est.frequencies_hz, est.h1[:, j], est.coherence[:, j], FUNC_FRF,
                            (_as_int(h.get("ordinate_spec_data_type")), _as_int(ref_h.get("ordinate_spec_data_type"))),
                            (_units(h, "ordinate_axis_units_lab"), _units(ref_h, "ordinate_axis_units_lab")), k))
    return out


def _reference_record(path: Path, spec: str, chans: dict[int, Channel], dmap: DofMap) -> int:
    """The record holding the reference channel ``spec`` (a channel, or a mapped ``side.DOF``)."""
    if spec.strip().startswith(("payload.", "base.")):
        target = parse_target(spec, "--reference")
        mapped = dmap.channel_of(target)
        if mapped is None:
            raise InputError(f"--reference: {spec} is not in {dmap.source}")
        want = mapped
    else:
        want = parse_channel(spec, "--reference")
    hits = [k for k, ch in chans.items() if ch.node == want.node and ch.axis == want.axis
            and (want.record is None or want.record == k)]
    if not hits:
        have = ", ".join(ch.label() for ch in list(chans.values())[:8])
        raise InputError(f"{path}: no time history on channel {want.label()} (the reference); "
                         f"the file has {have}{' …' if len(chans) > 8 else ''}")
    if len(hits) > 1:
        raise InputError(f"{path}: records {' and '.join(str(k) for k in hits)} both hold channel {want.label()}; "
                         f"name one as {want.label()}@RECORD")
    return hits[0]


def quantity_of(func: int, types: tuple[int, int], isolator: bool) -> str:
    """FRF quantity from the function type and the ordinate / denominator specific data types.

    ``isolator``: the element runs from a payload DOF to a base DOF (then a type-4 element whose types
    are not both known is a transmissibility).
    """
    num, den = types
    if func == FUNC_TRANSMISSIBILITY:
        return "transmissibility"
    known = num not in UNKNOWN_TYPES and den not in UNKNOWN_TYPES
    if known and num == den:
        return "transmissibility"
    if den in FORCE_TYPES and num in MOTION_QUANTITY:
        return MOTION_QUANTITY[num]
    if isolator and not known:
        return "transmissibility"
    return ""


def _assemble(path: Path, elements: list[_Element], dmap: DofMap, method: str,
              threshold: float | None) -> MeasuredFRF:
    """One (n_freq, n_out, n_in) matrix from the elements, labelled and sign-corrected by the map.

    ``threshold``: γ² below which elements with coherence are masked (None: no mask).
    """
    iso = []
    for e in elements:
        r, f = dmap.resolve(e.response), dmap.resolve(e.reference)
        if r is not None and f is not None and r[0].side == "payload" and f[0].side == "base":
            iso.append((e, r, f))
    cells: dict[tuple[str, str], tuple[_Element, int]] = {}
    quantities: list[str] = []
    if iso:
        for e, (rt, rs), (ft, fs) in iso:
            key = (rt.dof, ft.dof)
            if key in cells:
                raise InputError(f"{path}: records {cells[key][0].record} and {e.record} both give H {key[0]}/{key[1]} "
                                 f"(by {dmap.source}; --dof-map none reads the channels by name)")
            cells[key] = (e, rs * fs)
            quantities.append(quantity_of(e.func, e.types, isolator=True))
        outs = [d for d in DOF_NAMES if any(k[0] == d for k in cells)]
        ins = [d for d in DOF_NAMES if any(k[1] == d for k in cells)]
    else:
        def name(ch: Channel) -> tuple[str, int]:
            hit = dmap.resolve(ch)
            if hit is None:
                return ch.label(), ch.sign
            target: Target = hit[0]
            return target.label() + (f"@{ch.record}" if ch.record is not None else ""), hit[1]

        outs, ins = [], []
        for e in elements:
            (o, os_), (i, is_) = name(e.response), name(e.reference)
            if (o, i) in cells:  # the same element twice: tell the records apart
                o = f"{o}@{e.record}"
                if (o, i) in cells:
                    raise InputError(f"{path}: records {cells[(o, i)][0].record} and {e.record} both give H {o}/{i}")
            cells[(o, i)] = (e, os_ * is_)
            outs += [o] if o not in outs else []
            ins += [i] if i not in ins else []
            quantities.append(quantity_of(e.func, e.types, isolator=False))
    first = next(iter(cells.values()))[0]
    freqs = first.x
    h = np.full((freqs.size, len(outs), len(ins)), np.nan + 0j)
    coh = np.full(h.shape, np.nan) if first.coherence is not None else None
    for (o, i), (e, sign) in cells.items():
        if e.x.shape != freqs.shape or not np.allclose(e.x, freqs, rtol=1e-9):
            raise InputError(f"{path}: record {e.record} is on a different frequency axis than record {first.record}")
        h[:, outs.index(o), ins.index(i)] = e.data * sign
        if coh is not None and e.coherence is not None:
            coh[:, outs.index(o), ins.index(i)] = e.coherence
    if np.isnan(h.real).any():
        raise InputError(f"{path}: the FRF matrix is incomplete (some response/reference pairs missing)")
    known = sorted({q for q in quantities if q})
    if len(known) > 1:
        raise InputError(f"{path}: the records hold different quantities ({', '.join(known)}); one matrix needs one")
    quantity = known[0] if known and "" not in quantities else ""
    unit_set = {e.units for e, _ in cells.values()}
    units = unit_set.pop() if len(unit_set) == 1 else ("", "")
    kind = "transmissibility" if quantity == "transmissibility" else "frf"
    valid = None
    if coh is not None and threshold is not None and 0 < threshold < 1 and np.isfinite(coh).all():
        valid = coh >= threshold
    else:
        threshold = None
    return MeasuredFRF(freqs, h, tuple(outs), tuple(ins), coh, kind=kind, method=method, quantity=quantity,
                       units=units, valid=valid, coherence_threshold=threshold)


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
