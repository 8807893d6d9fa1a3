"""Simulated flights written as onboard logs: an ArduPilot DataFlash ``.bin``, or a real PX4 ULog plus a payload IMU.

The tlog writer (:func:`bench.sim.flight.write_flight_tlog`) models the telemetry link (losses, latency,
duplicates); an onboard log has none of that: every sample is written, stamped with the vehicle clock.

* :func:`write_flight_dataflash`: ``IMU`` records, the base IMU as instance 0 and the payload IMU as
  instance 1 (``drivers.onboard.write_imu_log``), ``TimeUS`` = the vehicle's boot-time stamp.
* :func:`write_flight_ulog`: the real ULog the base motion came from, copied whole, with the payload
  IMU added as ``sensor_combined`` instance 1 (``drivers.onboard.add_imu_instance``).  The base IMU of
  that log is the real airframe IMU (``sensor_combined`` instance 0, at the log's own rate); the
  simulated base IMU is not written.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

from bench.sim.flight import FlightSpecError, SimulatedFlight
from drivers.onboard import add_imu_instance, write_imu_log


def write_flight_dataflash(flight: SimulatedFlight, target: str | Path | BinaryIO, base_instance: int = 0,
                           payload_instance: int = 1) -> int:
    """Write both IMUs of ``flight`` as a DataFlash log of ``IMU`` records.

    Returns
    -------
    int
        Records written (FMT and unit records included).
    """
    if base_instance == payload_instance:
        raise FlightSpecError("DataFlash output: base and payload need different IMU instances")
    boot = flight.config.boot_offset_s
    start_us = int(round(boot * 1e6))
    imus = {base_instance: (flight.base.stamp_s - boot, flight.base.accel, flight.base.gyro),
            payload_instance: (flight.payload.stamp_s - boot, flight.payload.accel, flight.payload.gyro)}
    return write_imu_log(target, imus, start_us=start_us)


def write_flight_ulog(flight: SimulatedFlight, template: str | Path, target: str | Path,
                      payload_instance: int = 1) -> int:
    """Copy the real ULog ``template`` (the flight's base-motion source) with the payload IMU added.

    The payload samples are placed at their vehicle-clock stamps shifted to the log's time base: the
    flight's time 0 is ``flight.log_start_s`` into the log.

    Returns
    -------
    int
        Payload messages added.

    Raises
    ------
    FlightSpecError
        The flight's base motion did not come from a log.
    """
    if flight.base_source == "psd":
        raise FlightSpecError("ULog output needs a flight whose base motion comes from a real ULog (--base-from)")
    p = flight.payload
    t = p.stamp_s - flight.config.boot_offset_s + flight.log_start_s
    return add_imu_instance(template, target, t, p.accel, p.gyro, instance=payload_instance)
