"""The ``isobench`` command: one sub-command family per module ``procedures.cli_*``.

Each command module exposes ``register(subparsers)``; the handlers it installs (``func`` default)
take the parsed arguments and return the exit code.  Exit codes: 0 success / pass, 1 fail,
2 bad input, 3 geometrically unstable or aborted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from bench.errors import BenchError
from drivers.errors import DriverError
from ident.errors import InputError

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_ABORTED = 0, 1, 2, 3

COMMAND_MODULES: tuple[str, ...] = (
    "procedures.cli_model",
    "procedures.cli_bench",
    "procedures.cli_sim",
    "procedures.cli_record",
    "procedures.cli_ident",
    "procedures.cli_campaign",
    "procedures.cli_health",
    "procedures.cli_keys",
)

USER_ERRORS: tuple[type[BaseException], ...] = (InputError, DriverError, BenchError, OSError)


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and one-line messages (argparse's own default, made explicit)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available command family."""
    parser = _Parser(prog="isobench", description="Test bench and identification suite for 6-DOF isolators")
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("isobench")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        ver = "unknown"
    parser.add_argument("--version", action="version", version=f"isobench {ver}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``isobench`` console command."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args))
    except USER_ERRORS as exc:
        message = str(exc) or exc.__class__.__name__
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in message:
            message = f"{exc.filename}: {exc.strerror}"
        print(f"isobench: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("isobench: interrupted", file=sys.stderr)
        return EXIT_ABORTED
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
