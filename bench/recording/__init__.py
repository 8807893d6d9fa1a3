"""MCAP recording of bench sessions: raw CAN frames, sample blocks, status, commands, events, metadata.

Writer: :class:`SessionRecorder`.  Reader: :func:`read_recording` → :class:`Recording`; any MCAP file:
:func:`summarize_mcap`; raw frames → blocks check: :func:`verify_raw_frames`.
"""

from __future__ import annotations

from bench.errors import RecordingError
from bench.recording.reader import (
    ChannelSummary,
    Command,
    Event,
    Extent,
    FrameCheck,
    McapSummary,
    Recording,
    SensorRecord,
    read_recording,
    summarize_mcap,
    verify_raw_frames,
)
from bench.recording.writer import SessionRecorder

__all__ = [
    "ChannelSummary", "Command", "Event", "Extent", "FrameCheck", "McapSummary", "Recording", "RecordingError",
    "SensorRecord", "SessionRecorder", "read_recording", "summarize_mcap", "verify_raw_frames",
]
