"""Small framework for side-by-side benchmarks.

A benchmark module ``benchmarks/bench_*.py`` defines ``run() -> list[BenchmarkResult]``.  Every
result carries the figure, the baseline measured in the same run, their ratio and the target the
issue sets, so ``make bench`` can print and store them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class BenchmarkResult:
    """One benchmark figure.

    Attributes
    ----------
    name : str
    figure : float
        The measured quantity of the project's code (``unit``).
    baseline : float
        The same quantity for the baseline, measured in the same run.
    unit : str
    ratio : float
        How many times better the figure is than the baseline (> 1 is better), as defined by
        ``higher_is_better``.
    target_ratio : float or None
        Ratio the issue requires.
    higher_is_better : bool
        Whether a larger figure is better (throughput) or a smaller one (time).
    note : str
    """

    name: str
    figure: float
    baseline: float
    unit: str
    ratio: float
    target_ratio: float | None
    higher_is_better: bool
    note: str = ""

    @property
    def passed(self) -> bool | None:
        """Whether the target ratio was reached (None when there is no target)."""
        return None if self.target_ratio is None else self.ratio >= self.target_ratio

    def to_json(self) -> dict[str, Any]:
        """Plain dict for JSON output."""
        d = asdict(self)
        d["passed"] = self.passed
        return d


def best_time(fn: Callable[[], object], repeat: int = 5, number: int = 1) -> float:
    """Smallest wall time (s) of ``number`` calls of ``fn`` over ``repeat`` repetitions."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def time_ratio(name: str, figure_s: float, baseline_s: float, target: float | None, note: str = "") -> BenchmarkResult:
    """Result for a time figure (smaller is better): ratio = baseline / figure."""
    return BenchmarkResult(name=name, figure=figure_s, baseline=baseline_s, unit="s",
                           ratio=baseline_s / figure_s, target_ratio=target, higher_is_better=False, note=note)


def rate_ratio(name: str, figure: float, baseline: float, unit: str, target: float | None,
               note: str = "") -> BenchmarkResult:
    """Result for a rate figure (larger is better): ratio = figure / baseline."""
    return BenchmarkResult(name=name, figure=figure, baseline=baseline, unit=unit, ratio=figure / baseline,
                           target_ratio=target, higher_is_better=True, note=note)
