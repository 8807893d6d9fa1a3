"""Text tables and JSON objects of model results (modes, transmissibility, random, wind, optics)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from ident.dof import DOF_NAMES, ROTATIONS
from ident.kinematics.frames import G0
from ident.model.line_of_sight import JitterCase, LineOfSightReport
from ident.model.modes import ModalResult
from ident.model.random_vibration import RandomResponse, RandomTimeResponse
from ident.model.transmissibility import FrequencyResponse
from ident.model.wind import WindResponse

FORMULATION_TEXT = {
    "paper": "paper (J about the CoM, M as the paper prints it)",
    "rigid-body": "rigid-body (J and M about the same point)",
}


def modes_json(result: ModalResult) -> dict[str, Any]:
    """``{"formulation": …, "modes": [{"dof", "damped_hz", "undamped_hz", "damping_ratio"}, …]}``."""
    return {
        "formulation": result.formulation,
        "modes": [{"dof": m.dof, "damped_hz": m.damped_hz, "undamped_hz": m.undamped_hz,
                   "damping_ratio": m.damping_ratio} for m in result.modes],
    }


def modes_table(result: ModalResult, title: str) -> str:
    """Modal table as aligned text, ascending damped frequency."""
    lines = [title, f"formulation: {FORMULATION_TEXT[result.formulation]}", "",
             f"{'mode':>4}  {'DOF':<3}  {'damped (Hz)':>11}  {'undamped (Hz)':>13}  {'damping ratio':>13}"]
    for i, m in enumerate(result.modes, 1):
        lines.append(f"{i:>4}  {m.dof:<3}  {m.damped_hz:>11.2f}  {m.undamped_hz:>13.2f}  {m.damping_ratio:>13.3f}")
    return "\n".join(lines)


def transmissibility_csv(responses: list[FrequencyResponse], path: Path) -> None:
    """Write magnitude (dB) and phase (deg) of all 36 terms of each response to a CSV file."""
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        header = ["case", "frequency_hz"]
        for out_name in DOF_NAMES:
            for in_name in DOF_NAMES:
                header += [f"{out_name}/{in_name}_db", f"{out_name}/{in_name}_deg"]
        writer.writerow(header)
        for r in responses:
            mag = r.magnitude_db()
            phase = np.degrees(np.angle(r.matrix))
            for k, f in enumerate(r.frequencies_hz):
                row: list[Any] = [r.label, f"{f:.6g}"]
                for o in range(6):
                    for i in range(6):
                        row += [f"{mag[k, o, i]:.6g}", f"{phase[k, o, i]:.6g}"]
                writer.writerow(row)


def _peak(r: FrequencyResponse, o: int, i: int) -> tuple[float, float]:
    mag = np.abs(r.matrix[:, o, i])
    k = int(np.argmax(mag))
    return float(r.frequencies_hz[k]), float(20 * np.log10(mag[k]))


def transmissibility_table(responses: list[FrequencyResponse]) -> str:
    """Peak of each diagonal term (frequency, dB) and its value at the band's top, per case."""
    lines = [f"{'case':<16} {'term':<7} {'peak (Hz)':>9} {'peak (dB)':>9} {'at top (dB)':>11}"]
    for r in responses:
        for j, d in enumerate(DOF_NAMES):
            f, db = _peak(r, j, j)
            top = 20 * np.log10(abs(r.matrix[-1, j, j]))
            lines.append(f"{r.label:<16} {d + '/' + d:<7} {f:>9.2f} {db:>9.2f} {top:>11.2f}")
    return "\n".join(lines)


def random_json(resp: RandomResponse, check: RandomTimeResponse | None) -> dict[str, Any]:
    """Random-vibration result as a JSON object (SI units, names say the unit)."""
    out: dict[str, Any] = {
        "formulation": resp.formulation,
        "interpolation": resp.interpolation,
        "input_rms_g": resp.input_rms_g,
        "peak_statistic": f"{resp.peak_factor:g} sigma",
        "dofs": [{"dof": d, "rms": float(resp.displacement_rms[j]), "peak": float(resp.displacement_peak[j]),
                  "unit": "m" if j < 3 else "rad", "acceleration_rms": float(resp.acceleration_rms[j]),
                  "acceleration_unit": "m/s^2" if j < 3 else "rad/s^2"} for j, d in enumerate(DOF_NAMES)],
    }
    if check is not None:
        sig = check.significant()
        out["time_domain_check"] = {
            "duration_s": check.duration_s, "sample_rate_hz": check.sample_rate_hz,
            "rms": check.displacement_rms.tolist(), "max": check.displacement_max.tolist(),
            "relative_difference": check.relative_difference().tolist(),
            "compared": [DOF_NAMES[j] for j in np.flatnonzero(sig)],
            "max_relative_difference": float(np.abs(check.relative_difference()[sig]).max()),
        }
    return out


def random_table(resp: RandomResponse, check: RandomTimeResponse | None) -> str:
    """Random-vibration result as text."""
    lines = [f"input: {resp.input_rms_g:.3f} g RMS per axis ({resp.interpolation} interpolation of the PSD)",
             f"formulation: {FORMULATION_TEXT[resp.formulation]}; peaks are {resp.peak_factor:g}σ", "",
             f"{'DOF':<3} {'RMS':>12} {'peak':>12}  {'unit':<4} {'accel RMS':>12}"
             + ("  time-domain RMS   diff" if check is not None else "")]
    for j, d in enumerate(DOF_NAMES):
        scale, unit = (1e3, "mm") if j < 3 else (1e6, "µrad")
        acc = resp.acceleration_rms[j] / G0 if j < 3 else resp.acceleration_rms[j]
        acc_unit = "g" if j < 3 else "rad/s²"
        line = (f"{d:<3} {resp.displacement_rms[j] * scale:>12.5g} {resp.displacement_peak[j] * scale:>12.5g}  "
                f"{unit:<4} {acc:>9.4g} {acc_unit}")
        if check is not None:
            rel = check.relative_difference()[j] * 100
            note = f"{rel:+6.2f} %" if check.significant()[j] else "  (not excited)"
            line += f"  {check.displacement_rms[j] * scale:>12.5g}  {note}"
        lines.append(line)
    return "\n".join(lines)


def wind_json(resp: WindResponse, mean_drag_n: float) -> dict[str, Any]:
    """Wind result as a JSON object."""
    return {
        "formulation": resp.formulation, "mean_drag_n": mean_drag_n,
        "max_drag_n": float(resp.drag_n.max()), "min_drag_n": float(resp.drag_n.min()),
        "dofs": [{"dof": d, "static": float(resp.static[j]), "peak": float(resp.peak[j]),
                  "steady_amplitude": float(resp.steady_amplitude[j]), "unit": "m" if j < 3 else "rad"}
                 for j, d in enumerate(DOF_NAMES)],
    }


def wind_table(resp: WindResponse, mean_drag_n: float) -> str:
    """Wind result as text."""
    lines = [f"drag: {mean_drag_n:.2f} N at mean airspeed, {resp.drag_n.min():.2f} … {resp.drag_n.max():.2f} N "
             f"with gust; formulation {resp.formulation}", "",
             f"{'DOF':<3} {'static':>12} {'peak':>12} {'gust ampl.':>12}  unit"]
    for j, d in enumerate(DOF_NAMES):
        scale, unit = (1e3, "mm") if j < 3 else (1e6, "µrad")
        lines.append(f"{d:<3} {resp.static[j] * scale:>12.5g} {resp.peak[j] * scale:>12.5g} "
                     f"{resp.steady_amplitude[j] * scale:>12.5g}  {unit}")
    return "\n".join(lines)


def optics_json(report: LineOfSightReport) -> dict[str, Any]:
    """Line-of-sight result: ``{"bands": [{"name", "resolution_urad", "tolerance_urad", …}], "cases": …}``."""
    return {
        "formulation": report.formulation,
        "jitter_source": f"random vibration, {report.peak_factor:g} sigma peak rotation",
        "bands": [{"name": b.name, "resolution_urad": b.resolution_rad * 1e6,
                   "pixel_ifov_urad": b.pixel_ifov_rad * 1e6, "diffraction_limit_urad": b.diffraction_limit_rad * 1e6,
                   "limited_by": b.limited_by, "tolerance_urad": b.tolerance_rad * 1e6} for b in report.bands],
        "cases": [_case_json(c, report) for c in report.cases],
    }


def _case_json(case: JitterCase, report: LineOfSightReport) -> dict[str, Any]:
    out: dict[str, Any] = {"case": case.label, "broken_leg": case.broken_leg}
    if case.peak_rotation_rad is None or case.margin_rad is None:
        out.update({"error": "geometrically unstable", "unconstrained": list(case.unstable)})
        return out
    out["peak_rotation_urad"] = dict(zip(ROTATIONS, (case.peak_rotation_rad * 1e6).tolist(), strict=True))
    out["margins"] = [{"band": b.name,
                       "margin_urad": dict(zip(ROTATIONS, (case.margin_rad[k] * 1e6).tolist(), strict=True)),
                       "keeps_lock": bool(np.all(case.margin_rad[k] > 0))} for k, b in enumerate(report.bands)]
    return out


def optics_table(report: LineOfSightReport) -> str:
    """Line-of-sight result as text."""
    lines = [f"{'band':<8} {'IFOV':>8} {'diffr.':>8} {'resolution':>10} {'limit':<11} {'tolerance':>9}  (µrad)"]
    for b in report.bands:
        lines.append(f"{b.name:<8} {b.pixel_ifov_rad * 1e6:>8.3f} {b.diffraction_limit_rad * 1e6:>8.3f} "
                     f"{b.resolution_rad * 1e6:>10.3f} {b.limited_by:<11} {b.tolerance_rad * 1e6:>9.1f}")
    lines += ["", f"peak rotation ({report.peak_factor:g}σ, random vibration, formulation {report.formulation}) "
                  "and worst margin per band (µrad):",
              f"{'case':<14} {'Rx':>10} {'Ry':>10} {'Rz':>10}  " + "  ".join(f"{b.name:>12}" for b in report.bands)]
    for c in report.cases:
        if c.unstable:
            lines.append(f"{c.label:<14} geometrically unstable: DOF {', '.join(c.unstable)} unconstrained")
            continue
        assert c.peak_rotation_rad is not None and c.margin_rad is not None
        rot = " ".join(f"{v * 1e6:>10.4g}" for v in c.peak_rotation_rad)
        margins = "  ".join(f"{c.margin_rad[k].min() * 1e6:>+12.4g}" for k in range(len(report.bands)))
        lines.append(f"{c.label:<14} {rot}  {margins}")
    return "\n".join(lines)
