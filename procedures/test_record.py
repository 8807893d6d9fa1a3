"""Frozen test records and their JSON sink."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from procedures.measurements import Measurement

Verdict = Literal["PASS", "FAIL", "ABORTED"]
EXIT_CODES: dict[str, int] = {"PASS": 0, "FAIL": 1, "ABORTED": 3}


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class RecordingRef:
    """A recording the verdict rests on: which run, where, and its hash."""

    run: str
    path: str
    sha256: str


@dataclass(frozen=True)
class PartialRef:
    """A partial recording kept in the campaign directory (an interrupted or aborted attempt), never analysed."""

    run: str
    path: str
    sha256: str
    why: str


@dataclass(frozen=True)
class TestRecord:
    """Everything the verdict of one acceptance test rests on.

    Attributes
    ----------
    serial, operator : str
    started_utc, finished_utc : str
        ISO 8601 times.
    software_version : str
    procedure : str
        Path of the procedure file; ``procedure_sha256`` its hash.
    isolator, variant, formulation : str
    bench : str
        ``"simulated"`` or the bench file's path.
    faults : tuple of str
        Injected faults (simulated bench only).
    recordings : tuple of RecordingRef
    measurements : tuple of Measurement
    verdict : {"PASS", "FAIL", "ABORTED"}
    abort_reason : str
    failed_legs : tuple of int
        Legs named by the failed per-leg measurements.
    interruptions : int
        Times the campaign was interrupted (SIGINT, or killed: found when resumed).
    partials : tuple of PartialRef
        Every partial recording kept (interrupted or aborted attempts), none of them analysed.
    """

    __test__ = False  # not a pytest test class

    serial: str
    operator: str
    started_utc: str
    finished_utc: str
    software_version: str
    procedure: str
    procedure_sha256: str
    isolator: str
    variant: str
    formulation: str
    bench: str
    faults: tuple[str, ...]
    recordings: tuple[RecordingRef, ...]
    measurements: tuple[Measurement, ...]
    verdict: Verdict
    abort_reason: str = ""
    failed_legs: tuple[int, ...] = field(default=())
    interruptions: int = 0
    partials: tuple[PartialRef, ...] = field(default=())

    @property
    def exit_code(self) -> int:
        """0 pass, 1 fail, 3 aborted."""
        return EXIT_CODES[self.verdict]

    def failed(self) -> list[Measurement]:
        """Measurements that failed."""
        return [m for m in self.measurements if m.outcome == "FAIL"]

    def to_json(self) -> dict[str, Any]:
        """Plain dict for JSON."""
        return {
            "serial": self.serial, "operator": self.operator, "started_utc": self.started_utc,
            "finished_utc": self.finished_utc, "software_version": self.software_version,
            "procedure": self.procedure, "procedure_sha256": self.procedure_sha256,
            "isolator": self.isolator, "variant": self.variant, "formulation": self.formulation,
            "bench": self.bench, "faults": list(self.faults),
            "recordings": [{"run": r.run, "path": r.path, "sha256": r.sha256} for r in self.recordings],
            "measurements": [m.to_json() for m in self.measurements],
            "verdict": self.verdict, "abort_reason": self.abort_reason, "failed_legs": list(self.failed_legs),
            "interruptions": self.interruptions,
            "partial_recordings": [{"run": r.run, "path": r.path, "sha256": r.sha256, "why": r.why}
                                   for r in self.partials],
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> TestRecord:
        """Inverse of :meth:`to_json`."""
        return cls(
            serial=d["serial"], operator=d["operator"], started_utc=d["started_utc"],
            finished_utc=d["finished_utc"], software_version=d["software_version"], procedure=d["procedure"],
            procedure_sha256=d["procedure_sha256"], isolator=d["isolator"], variant=d["variant"],
            formulation=d["formulation"], bench=d["bench"], faults=tuple(d["faults"]),
            recordings=tuple(RecordingRef(**r) for r in d["recordings"]),
            measurements=tuple(Measurement.from_json(m) for m in d["measurements"]),
            verdict=d["verdict"], abort_reason=d.get("abort_reason", ""),
            failed_legs=tuple(d.get("failed_legs", ())), interruptions=int(d.get("interruptions", 0)),
            partials=tuple(PartialRef(**r) for r in d.get("partial_recordings", ())),
        )


def write_record(record: TestRecord, path: str | Path) -> None:
    """JSON sink: write atomically (temporary file, then rename)."""
    p = Path(path)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(record.to_json(), indent=2))
    tmp.replace(p)


def read_record(path: str | Path) -> TestRecord:
    """Read a record written by :func:`write_record`."""
    return TestRecord.from_json(json.loads(Path(path).read_text()))
