"""Run every benchmark module ``benchmarks/bench_*.py``; print figure, baseline, ratio; write JSON.

Usage: ``python -m benchmarks.run [--only SUBSTRING] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
from pathlib import Path

from benchmarks.framework import BenchmarkResult


def discover() -> list[str]:
    """Names of the benchmark modules, sorted."""
    here = Path(__file__).resolve().parent
    return sorted(f"benchmarks.{m.name}" for m in pkgutil.iter_modules([str(here)]) if m.name.startswith("bench_"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--only", default="", help="run only modules whose name contains this")
    parser.add_argument("--json", type=Path, default=None, help="write the results to this JSON file")
    args = parser.parse_args(argv)
    results: list[BenchmarkResult] = []
    for name in discover():
        if args.only and args.only not in name:
            continue
        print(f"# {name}", flush=True)
        module = importlib.import_module(name)
        for r in module.run():
            results.append(r)
            verdict = "" if r.passed is None else ("  PASS" if r.passed else "  BELOW TARGET")
            target = "" if r.target_ratio is None else f" (target ≥ {r.target_ratio:g}×)"
            print(f"{r.name}: figure {r.figure:.6g} {r.unit}, baseline {r.baseline:.6g} {r.unit}, "
                  f"ratio {r.ratio:.2f}×{target}{verdict}" + (f"  [{r.note}]" if r.note else ""), flush=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps([r.to_json() for r in results], indent=2))
        print(f"wrote {args.json}")
    return 0 if all(r.passed is not False for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
