"""The analysis of a campaign as plain data, stored beside its records (``analysis.json``).

Everything the report shows is here, so ``isobench report DIR`` re-renders it without re-running
the identification.  Complex arrays are stored as ``[real, imag]`` pairs.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ident.identification.modal.plscf import StabilizationPoints
from ident.linalg import ComplexArray, FloatArray


@dataclass(frozen=True)
class ModeRow:
    """One row of the Table 3-style comparison (DOF order).

    Attributes
    ----------
    dof : str
    model_hz, model_damping : float
        Model damped frequency (Hz) and damping ratio, judged formulation.
    other_model_hz : float
        Model damped frequency in the other formulation (Hz).
    measured_hz, measured_damping : float
        Identified (NaN when not found).
    measured_hz_std, measured_damping_std : float
    mac : float
        MAC between the identified and the model shape of this DOF (NaN when not found).
    """

    dof: str
    model_hz: float
    model_damping: float
    other_model_hz: float
    measured_hz: float
    measured_damping: float
    measured_hz_std: float
    measured_damping_std: float
    mac: float

    @property
    def relative_error(self) -> float:
        """(measured − model)/model."""
        return (self.measured_hz - self.model_hz) / self.model_hz


@dataclass(frozen=True)
class LegRow:
    """Identified condition of one leg."""

    leg: int
    stiffness_ratio: float
    stiffness_ratio_std: float
    damping_ratio_to_nominal: float
    state: str


@dataclass(frozen=True)
class BandMargin:
    """Line-of-sight margin of one band predicted from the identified model."""

    band: str
    tolerance_urad: float
    peak_rotation_urad: tuple[float, float, float]

    @property
    def margin_urad(self) -> float:
        """Tolerance minus the largest peak rotation (µrad)."""
        return self.tolerance_urad - max(self.peak_rotation_urad)


@dataclass(frozen=True)
class CampaignAnalysis:
    """Identification, comparison and updating results of one campaign.

    Attributes
    ----------
    formulation, other_formulation : str
        The judged formulation and the other one.
    frequencies_hz : (n_freq,) array
    measured : (n_freq, 6, 6) complex array
        Measured transmissibility about the payload centre (outputs, inputs in DOF order).
    model, other_model : (n_freq, 6, 6) complex arrays
        Model transmissibility of both formulations on the same lines.
    cmif : (n_freq, k) array
        Singular values of the measured matrix per line.
    modes : tuple of ModeRow
    mac : (6, 6) array
        Identified shapes (rows, DOF order) against model shapes (columns, DOF order).
    better_formulation, fit_metric : str
    fit_factor : float
        Worse metric / better metric.
    fit_metrics : dict
        Metric value per formulation.
    legs : tuple of LegRow
    line_of_sight : tuple of BandMargin
    stabilization : StabilizationPoints
    identifiability : dict
        Condition number and strongly correlated parameter pairs.
    """

    formulation: str
    other_formulation: str
    frequencies_hz: FloatArray
    measured: ComplexArray
    model: ComplexArray
    other_model: ComplexArray
    cmif: FloatArray
    modes: tuple[ModeRow, ...]
    mac: FloatArray
    better_formulation: str
    fit_metric: str
    fit_factor: float
    fit_metrics: dict[str, float]
    legs: tuple[LegRow, ...]
    line_of_sight: tuple[BandMargin, ...]
    stabilization: StabilizationPoints
    identifiability: dict[str, Any] = field(default_factory=dict)


def _c(a: ComplexArray) -> list[Any]:
    return np.stack([a.real, a.imag], axis=-1).tolist()


def _from_c(x: Any) -> ComplexArray:
    arr = np.asarray(x, dtype=float)
    return arr[..., 0] + 1j * arr[..., 1]


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not np.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x


def _nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


def write_analysis(analysis: CampaignAnalysis, path: str | Path) -> None:
    """Write ``analysis.json`` (atomically)."""
    d = {
        "formulation": analysis.formulation, "other_formulation": analysis.other_formulation,
        "frequencies_hz": analysis.frequencies_hz.tolist(), "measured": _c(analysis.measured),
        "model": _c(analysis.model), "other_model": _c(analysis.other_model), "cmif": analysis.cmif.tolist(),
        "modes": [asdict(m) for m in analysis.modes], "mac": np.where(np.isfinite(analysis.mac), analysis.mac,
                                                                       -1.0).tolist(),
        "better_formulation": analysis.better_formulation, "fit_metric": analysis.fit_metric,
        "fit_factor": analysis.fit_factor, "fit_metrics": analysis.fit_metrics,
        "legs": [asdict(leg) for leg in analysis.legs],
        "line_of_sight": [asdict(b) for b in analysis.line_of_sight],
        "stabilization": asdict(analysis.stabilization), "identifiability": analysis.identifiability,
    }
    p = Path(path)
    tmp = p.with_suffix(".tmp")
    tmp.write_text(json.dumps(_clean(d)))
    tmp.replace(p)


def _mode_row(m: dict[str, Any]) -> ModeRow:
    return ModeRow(dof=str(m["dof"]), **{k: _nan(v) for k, v in m.items() if k != "dof"})


def read_analysis(path: str | Path) -> CampaignAnalysis:
    """Read ``analysis.json``."""
    d = json.loads(Path(path).read_text())
    mac = np.asarray(d["mac"], dtype=float)
    mac[mac < 0] = np.nan
    return CampaignAnalysis(
        formulation=d["formulation"], other_formulation=d["other_formulation"],
        frequencies_hz=np.asarray(d["frequencies_hz"], float), measured=_from_c(d["measured"]),
        model=_from_c(d["model"]), other_model=_from_c(d["other_model"]),
        cmif=np.asarray(d["cmif"], float),
        modes=tuple(_mode_row(m) for m in d["modes"]),
        mac=mac, better_formulation=d["better_formulation"], fit_metric=d["fit_metric"],
        fit_factor=float(d["fit_factor"]), fit_metrics={k: _nan(v) for k, v in d["fit_metrics"].items()},
        legs=tuple(LegRow(leg=int(x["leg"]), stiffness_ratio=_nan(x["stiffness_ratio"]),
                          stiffness_ratio_std=_nan(x["stiffness_ratio_std"]),
                          damping_ratio_to_nominal=_nan(x["damping_ratio_to_nominal"]), state=str(x["state"]))
                   for x in d["legs"]),
        line_of_sight=tuple(BandMargin(b["band"], float(b["tolerance_urad"]), tuple(b["peak_rotation_urad"]))
                            for b in d["line_of_sight"]),
        stabilization=StabilizationPoints(
            order=tuple(d["stabilization"]["order"]), damped_hz=tuple(d["stabilization"]["damped_hz"]),
            damping=tuple(d["stabilization"]["damping"]), label=tuple(d["stabilization"]["label"]),
            band_hz=tuple(d["stabilization"]["band_hz"])),
        identifiability=d.get("identifiability", {}),
    )
