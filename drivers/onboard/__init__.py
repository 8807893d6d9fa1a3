"""Onboard flight logs: PX4 ULog (pyulog) and ArduPilot DataFlash (pymavlink DFReader) read into the same
IMU streams as a MAVLink .tlog; format detection from the content; a DataFlash writer; the airframe's
motion from a log for simulated flights.
"""

from drivers.onboard.airframe import FRD_TO_ISOLATOR, AirframeMotion, airframe_motion, airframe_motion_from_log
from drivers.onboard.counts import OnboardCounts
from drivers.onboard.dataflash import default_ardupilot_streams, read_dataflash
from drivers.onboard.dataflash_format import ACC, GYR, IMU, DataFlashFormat
from drivers.onboard.dataflash_writer import DataFlashWriter, imu_block, write_imu_log
from drivers.onboard.detect import NOT_A_LOG, LogFormat, NotAFlightLog, detect_format
from drivers.onboard.mapping import OnboardImu, SensorSource, check_streams, onboard_imu_from_table
from drivers.onboard.read import OnboardSelection, read_flight_log
from drivers.onboard.ulog import default_px4_streams, read_ulog
from drivers.onboard.ulog_writer import add_imu_instance

__all__ = [
    "ACC", "FRD_TO_ISOLATOR", "GYR", "IMU", "NOT_A_LOG", "AirframeMotion", "DataFlashFormat", "DataFlashWriter",
    "LogFormat", "NotAFlightLog", "OnboardCounts", "OnboardImu", "OnboardSelection", "SensorSource",
    "add_imu_instance", "airframe_motion", "airframe_motion_from_log", "check_streams", "default_ardupilot_streams",
    "default_px4_streams", "detect_format", "imu_block", "onboard_imu_from_table", "read_dataflash",
    "read_flight_log", "read_ulog", "write_imu_log",
]
