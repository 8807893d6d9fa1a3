"""What an onboard log contained: :class:`~drivers.mavlink.tlog.TelemetryCounts` plus onboard-only counts.

The MAVLink counts keep their names so that a replay reports every format alike; for onboard logs they
mean:

===================  ==============================================================================
``frames``           records read: ULog data messages of the topics the mapping reads (pyulog is
                     asked for those topics only); DataFlash records of every type, FMT included
``bytes``            size of the file
``bad_bytes``        DataFlash: bytes outside any complete record (garbage, a cut final record);
                     ULog: 0 — pyulog resyncs without telling how much it skipped (see ``corrupt``)
``crc_failures``     0: neither format has a checksum
``unknown_messages`` DataFlash: records whose type no FMT record defined; ULog: 0
``foreign_system``   0 (one vehicle per log)
``mavlink1/2``       0
``truncated``        DataFlash: the file ends inside a record; ULog: not reported by pyulog (False)
``sources``          ``"topic[instance]" → messages`` (ULog, topics read) or ``"NAME" → records``
                     (DataFlash, every type)
===================  ==============================================================================

Added: ``format`` (``"ulog"`` or ``"dataflash"``), ``dropouts`` and ``dropout_s`` (ULog dropout
messages: the logger's own count of data it could not write, and their total duration; 0 for
DataFlash, which does not log its losses) and ``corrupt`` (pyulog's file-corruption flag; DataFlash:
bad bytes before the end of the file).  Streams carry their own gaps, duplicates and out-of-order counts.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.mavlink.tlog import TelemetryCounts


@dataclass(frozen=True)
class OnboardCounts(TelemetryCounts):
    """Counts of an onboard log (see the module docstring for what each field means per format)."""

    format: str = "ulog"
    dropouts: int = 0
    dropout_s: float = 0.0
    corrupt: bool = False

    def to_json(self) -> dict[str, object]:
        """The tlog keys plus ``format``, ``dropouts``, ``dropout_s`` and ``corrupt``."""
        out = super().to_json()
        out.update({"format": self.format, "dropouts": self.dropouts, "dropout_s": round(self.dropout_s, 6),
                    "corrupt": self.corrupt})
        return out


def onboard_counts(fmt: str, records: int, size: int, sources: dict[str, int], *, bad_bytes: int = 0,
                   unknown: int = 0, truncated: bool = False, dropouts: int = 0, dropout_s: float = 0.0,
                   corrupt: bool = False) -> OnboardCounts:
    """Counts with the MAVLink-only fields at zero."""
    return OnboardCounts(frames=records, bytes=size, bad_bytes=bad_bytes, crc_failures=0, unknown_messages=unknown,
                         foreign_system=0, mavlink1=0, mavlink2=0, truncated=truncated, sources=sources,
                         format=fmt, dropouts=dropouts, dropout_s=dropout_s, corrupt=corrupt)
