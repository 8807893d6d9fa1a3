"""``isobench record info RUN.mcap [--json]``: what a recording holds.

isobench recordings: duration, channels with message counts and rates, sensors with sample rates
and lost samples, events, metadata keys, attachments.  MCAP files from other writers are summarised
generically and said plainly not to be isobench recordings.  A file cut short (a killed recorder) is
summarised up to its last complete record, a damaged chunk is skipped and the time range it lost
listed (``DAMAGED:`` lines, ``lost_ranges`` and ``data_quality`` in JSON); the command then reports the
truncation or damage as a one-line error with exit code 2; garbage is a one-line error, exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bench.errors import RecordingError
from procedures.cli_keys import register_verify

if TYPE_CHECKING:
    from bench.recording import McapSummary, Recording

EXIT_OK, EXIT_BAD_INPUT = 0, 2


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``record`` and its sub-commands."""
    record = sub.add_parser("record", help="inspect MCAP session recordings")
    rsub = record.add_subparsers(dest="record_command", required=True)
    info = rsub.add_parser("info", help="summarise a recording (duration, channels, rates, sensors, events)")
    info.add_argument("path", type=Path, metavar="RUN.mcap")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.add_argument("--events", type=int, default=20, metavar="N", help="list at most N events (default 20)")
    info.set_defaults(func=run_info)
    register_verify(rsub)


def _finite(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000  # type: ignore[assignment]
    return f"{n} B"  # pragma: no cover


def summary_dict(summary: McapSummary, recording: Recording | None) -> dict[str, Any]:
    """Everything ``record info`` reports, as plain JSON-able data."""
    ext = summary.extent
    out: dict[str, Any] = {
        "file": summary.source, "isobench": summary.is_isobench,
        "kind": summary.metadata.get("isobench", {}).get("isobench.kind"),
        "profile": summary.profile, "library": summary.library, "size_bytes": ext.size,
        "truncated": ext.truncated, "incomplete_bytes": ext.lost_bytes, "incomplete_record": ext.incomplete_record,
        "chunks": ext.chunks, "corrupt_chunks": ext.corrupt_chunks, "summary_damaged": ext.summary_damaged,
        "lost_ranges": [{"offset": d.offset, "bytes": d.length, "what": d.what, "reason": d.reason,
                         "start_s": _finite(d.start_s), "end_s": _finite(d.end_s), "range_from": d.range_from}
                        for d in ext.damage],
        "chunk_compressions": summary.chunk_compressions, "messages": summary.messages,
        "start_s": _finite(summary.start_s), "end_s": _finite(summary.end_s), "duration_s": summary.duration_s,
        "channels": [{"topic": c.topic, "message_encoding": c.message_encoding, "schema": c.schema_name,
                      "schema_encoding": c.schema_encoding, "messages": c.messages, "rate_hz": c.rate_hz,
                      "first_s": _finite(c.first_s), "last_s": _finite(c.last_s)} for c in summary.channels],
        "metadata": {name: sorted(values) for name, values in summary.metadata.items()},
        "attachments": [{"name": n, "media_type": m, "bytes": s} for n, m, s in summary.attachments],
    }
    if recording is not None:
        out["duration_s"] = recording.duration_s
        out["raw_frames"] = recording.frame_count
        out["sensors"] = [{
            "name": s.name, "platform": s.platform, "samples": int(s.counter.size),
            "sample_rate_hz": _finite(s.sample_rate_hz),
            "measured_rate_hz": _finite(_measured_rate(s.counter, s.time_s)),
            "lost_samples": s.lost, "gaps": s.gaps, "blocks": s.blocks,
            "accel": s.accel is not None, "gyro": s.gyro is not None,
            "first_counter": int(s.counter[0]) if s.counter.size else None,
            "last_counter": int(s.counter[-1]) if s.counter.size else None} for s in recording.sensors.values()]
        out["events"] = [{"time_s": e.time_s, "kind": e.kind, "message": e.message} for e in recording.events]
        out["commands"] = len(recording.commands)
        out["devices"] = list(recording.devices)
        out["excitation"] = recording.excitation
        q = recording.quality
        out["data_quality"] = {"verdict": q.verdict, "reasons": list(q.reasons), "lost_time_s": q.lost_time_s}
    return out


def _measured_rate(counter: Any, time_s: Any) -> float:
    if counter.size < 2 or not time_s[-1] > time_s[0]:
        return float("nan")
    return float((counter[-1] - counter[0]) / (time_s[-1] - time_s[0]))


def _print_text(d: dict[str, Any], max_events: int) -> None:
    p = print
    if d["isobench"]:
        p(f"{d['file']}: isobench recording ({d['kind']}), written by {d['library'] or 'unknown'}")
    elif d["truncated"] and str(d["library"]).startswith("isobench"):
        p(f"{d['file']}: isobench recording cut short before its metadata (written by {d['library']})")
    else:
        p(f"{d['file']}: not an isobench recording — MCAP from {d['library'] or 'an unknown writer'}"
          f"{' (profile ' + d['profile'] + ')' if d['profile'] else ''}; generic summary")
    comp = ", ".join(f"{n} {k or 'uncompressed'}" for k, n in sorted(d["chunk_compressions"].items())) or "none"
    p(f"duration: {d['duration_s']:.3f} s   messages: {d['messages']}   chunks: {comp}   "
      f"size: {_size(d['size_bytes'])}")
    if d["truncated"]:
        cut = f" ({d['incomplete_record']})" if d["incomplete_record"] else " (no footer)"
        p(f"TRUNCATED: {d['incomplete_bytes']} bytes after the last complete record are unreadable{cut}")
    for r in d["lost_ranges"]:
        when = (f"{r['start_s']:.3f}-{r['end_s']:.3f} s lost ({r['range_from']})"
                if r["start_s"] is not None and r["end_s"] is not None else "time range unknown")
        p(f"DAMAGED: {r['what']} at byte {r['offset']} ({r['bytes']} bytes, {r['reason']}) skipped; {when}")
    if d["summary_damaged"]:
        p("DAMAGED: summary or footer (the data were read by a linear scan)")
    if d.get("data_quality"):
        q = d["data_quality"]
        p(f"data quality: {q['verdict']}" + (f" ({'; '.join(q['reasons'])})" if q["reasons"] else ""))
    if d.get("excitation"):
        e = d["excitation"]
        p("excitation: " + ", ".join(f"{k}={e[k]}" for k in ("axis", "kind", "from_hz", "to_hz", "rate_oct_per_min",
                                                                 "amplitude", "unit") if e.get(k) is not None))
    p("channels:")
    width = max([len(c["topic"]) for c in d["channels"]] + [5])
    p(f"  {'topic':<{width}}  {'encoding':<12} {'schema':<40} {'messages':>9} {'rate Hz':>9}")
    for c in d["channels"]:
        schema = c["schema"] + (f" ({c['schema_encoding']})" if c["schema_encoding"] else "")
        p(f"  {c['topic']:<{width}}  {c['message_encoding']:<12} {schema:<40} {c['messages']:>9} {c['rate_hz']:>9.2f}")
    if "sensors" in d:
        p(f"raw CAN frames: {d['raw_frames']}")
        p("sensors:")
        p(f"  {'name':<12} {'platform':<8} {'samples':>9} {'rate Hz':>9} {'measured':>9} {'lost':>6} {'gaps':>5}"
          "  inst.")
        for s in d["sensors"]:
            inst = "+".join(x for x in ("accel", "gyro") if s[x])
            rate = "-" if s["sample_rate_hz"] is None else f"{s['sample_rate_hz']:.1f}"
            meas = "-" if s["measured_rate_hz"] is None else f"{s['measured_rate_hz']:.1f}"
            p(f"  {s['name']:<12} {s['platform'] or '?':<8} {s['samples']:>9} {rate:>9} {meas:>9} "
              f"{s['lost_samples']:>6} {s['gaps']:>5}  {inst}")
        events = d["events"]
        p(f"events: {len(events)}" + (f" (first {max_events} shown)" if len(events) > max_events else ""))
        for e in events[:max_events]:
            p(f"  {e['time_s']:10.3f} s  {e['kind']:<12} {e['message']}")
    for name, keys in d["metadata"].items():
        p(f"metadata {name!r}: {', '.join(keys)}")
    if d["attachments"]:
        p("attachments: " + ", ".join(f"{a['name']} ({_size(a['bytes'])})" for a in d["attachments"]))


def run_info(args: argparse.Namespace) -> int:
    """Handler of ``record info``."""
    from bench.recording import read_recording, summarize_mcap

    path: Path = args.path
    if not path.is_file():
        raise RecordingError(f"{path}: no such file" if not path.exists() else f"{path}: not a file")
    summary = summarize_mcap(path)
    recording = read_recording(path) if summary.is_isobench else None
    d = summary_dict(summary, recording)
    if args.json:
        print(json.dumps(d, indent=2, default=str))
    else:
        _print_text(d, max(0, args.events))
    if summary.extent.truncated:
        print(f"isobench: error: {path}: truncated MCAP file ({summary.extent.lost_bytes} bytes incomplete"
              f" after {summary.extent.chunks} complete chunks; summarised up to the last complete record)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    ext = summary.extent
    if ext.damaged or ext.summary_damaged:
        lost = sum(x.duration_s for x in ext.damage)
        what = (f"{len(ext.damage)} damaged stretch(es) skipped ({ext.corrupt_chunks} chunks, {lost:.3g} s lost)"
                if ext.damaged else "damaged summary or footer")
        print(f"isobench: error: {path}: damaged MCAP file: {what}; every intact chunk was read", file=sys.stderr)
        return EXIT_BAD_INPUT
    return EXIT_OK
