"""Simulated bench devices: shaker, rotary stage and sensor nodes on a python-can virtual bus.

They are peers of the real devices: they answer the host's frames with exactly the frames of
``isobench.dbc`` (ACK / NACK with sequence numbers, status, heartbeats, alarms, streaming frames), so
the drivers run unchanged against them.  The base moves as the controllers command it
(:mod:`bench.sim.excitation`), the payload answers through the isolator model
(:class:`bench.sim.plant.IsolatorPlant`), and each sensor node samples its platform on its own
clock with noise, bias, saturation and the wire's quantisation.  Faults (:mod:`bench.faults`) change
the devices' behaviour.

Modules: :mod:`~bench.sim.devices.sender` (the devices' end of the virtual channel),
:mod:`~bench.sim.devices.device` (command answers, heartbeats), :mod:`~bench.sim.devices.drives`
(shaker, stage), :mod:`~bench.sim.devices.sensor_node` (sensor nodes and their streaming frames),
:mod:`~bench.sim.devices.frame_faults` (dropped, duplicated, delayed, corrupted frames),
:mod:`~bench.sim.devices.bench` (:class:`SimulatedBench`, :class:`SimTruth`).
"""

from __future__ import annotations

from bench.sim.devices.bench import SimTruth, SimulatedBench

__all__ = ["SimTruth", "SimulatedBench"]
