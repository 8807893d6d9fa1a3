"""MCAP recording of bench sessions: raw CAN frames, sample blocks, status, commands, events, metadata.

Writer: :class:`SessionRecorder` (:mod:`~bench.recording.writer`).  Any MCAP file:
:func:`summarize_mcap` (:mod:`~bench.recording.mcap_file`; damaged chunks skipped and described as
:class:`Damage` by :mod:`~bench.recording.mcap_salvage`).  What a recording lost and whether it can be
analysed: :class:`DataQuality` (:mod:`~bench.recording.quality`).  An isobench recording:
:func:`read_recording` → :class:`Recording` (:mod:`~bench.recording.reader`); raw frames → blocks
check: :func:`verify_raw_frames` (:mod:`~bench.recording.frame_check`).  Recordings → identification
inputs: :mod:`bench.recording.analysis` (imported on its own: it pulls in the estimators).
"""

from __future__ import annotations

from bench.errors import RecordingError
from bench.recording.frame_check import FrameCheck, verify_raw_frames
from bench.recording.mcap_file import ChannelSummary, Extent, McapSummary, summarize_mcap
from bench.recording.mcap_salvage import Damage
from bench.recording.quality import DataQuality
from bench.recording.reader import Command, Event, Recording, SensorRecord, read_recording
from bench.recording.writer import SessionRecorder

__all__ = [
    "ChannelSummary", "Command", "Damage", "DataQuality", "Event", "Extent", "FrameCheck", "McapSummary",
    "Recording", "RecordingError", "SensorRecord", "SessionRecorder", "read_recording", "summarize_mcap",
    "verify_raw_frames",
]
