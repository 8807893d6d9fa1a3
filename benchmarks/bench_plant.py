"""Simulated physics of a sweep: excitation → plant → four sensor nodes, against real time.

A Tx sweep 1 → 100 Hz at 2 oct/min (201 s of bench time) on a 4 kHz plant grid, advanced in 50 ms
blocks as a simulated bench would, with two base and two payload sensor nodes at 2 kHz (accel + gyro).
The issue requires the whole simulated sweep (CAN traffic included) to run ≥ 50× faster than real
time, so the physics alone must leave most of that budget to the bus: its figure is the wall time,
the baseline the sweep's bench duration.  A second figure compares the plant's modal fast path with
the direct 12-state recursion on the same input.
"""

from __future__ import annotations

import time

import numpy as np

from bench.sim.excitation import SineSweep
from bench.sim.plant import IsolatorPlant
from bench.sim.sensors import SensorSpec, SimulatedSensor, base_platform_motion, sample_group
from benchmarks.framework import BenchmarkResult, best_time, time_ratio
from ident.model.formulation import system_matrices
from ident.model.isolator_file import load_isolator

DT = 1.0 / 4000.0
BLOCK = 200  # steps: 50 ms


def _sweep_physics(sweep: SineSweep, plant: IsolatorPlant, sensors: list[SimulatedSensor]) -> int:
    n_total = int(sweep.duration_s / DT)
    samples = 0
    for lo in range(0, n_total, BLOCK):
        t = (lo + 1 + np.arange(min(BLOCK, n_total - lo))) * DT
        m = sweep.motion(t)
        tw, tr, ta = m.twist(), m.twist_rate(), m.twist_accel()
        r = plant.payload_about_centre(plant.advance(plant.base_input(tw), plant.base_input(tr),
                                                     plant.base_input(ta)))
        base = base_platform_motion(t, tw, tr, ta, m.twist_jerk())
        for blk in sample_group(sensors[:2], base) + sample_group(sensors[2:], r):
            samples += len(blk)
    return samples


def run() -> list[BenchmarkResult]:
    iso = load_isolator().isolator
    sm = system_matrices(iso)
    sweep = SineSweep.create("Tx", 1.0, 100.0, "0.5g", rate_oct_per_min=2.0, ramp_s=1.0)

    def fresh() -> tuple[IsolatorPlant, list[SimulatedSensor]]:
        plant = IsolatorPlant(sm, DT, height_m=iso.layout.height)
        sensors = [SimulatedSensor(SensorSpec(f"n{i}", "base" if i < 2 else "payload",
                                              np.array([0.1 * (-1) ** i, 0.05, 0.0]), gyro=True, seed=i))
                   for i in range(4)]
        return plant, sensors

    t0 = time.perf_counter()
    samples = _sweep_physics(sweep, *fresh())
    t_first = time.perf_counter() - t0
    t_phys = min(t_first, best_time(lambda: _sweep_physics(sweep, *fresh()), repeat=2))

    # plant alone: modal path against the direct recursion, 20 s of the same drive
    n = int(20.0 / DT)
    t = (np.arange(n) + 1) * DT
    m = sweep.motion(t)
    p = np.zeros((n, 6))
    v = np.zeros((n, 6))
    p[:, 0], v[:, 0] = m.displacement, m.velocity

    def modal() -> None:
        pl = IsolatorPlant(sm, DT)
        for lo in range(0, n, BLOCK):
            pl.advance(p[lo:lo + BLOCK], v[lo:lo + BLOCK])

    def direct() -> None:
        pl = IsolatorPlant(sm, DT, modal=False)
        for lo in range(0, n, BLOCK):
            pl.advance(p[lo:lo + BLOCK], v[lo:lo + BLOCK])

    t_modal = best_time(modal, repeat=3)
    t_direct = best_time(direct, repeat=1)
    return [
        time_ratio("sweep physics (excitation, plant, 4 sensors) vs real time", t_phys, sweep.duration_s, 50.0,
                   note=f"Tx 1–100 Hz at 2 oct/min, {sweep.duration_s:.0f} s of bench time, 4 kHz grid, "
                        f"50 ms blocks, {samples} samples; baseline: the sweep's bench duration"),
        time_ratio("plant modal recursion vs direct 12-state recursion (20 s, 50 ms blocks)", t_modal, t_direct,
                   None, note="same exact discretisation; baseline: x[k+1] = Φ x[k] + Γ0 u[k] + Γ1 u[k+1] loop"),
    ]
