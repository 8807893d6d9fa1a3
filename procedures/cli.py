"""The ``isobench`` command: one sub-command family per module ``procedures.cli_*``.

Each command module exposes ``register(subparsers)``; the handlers it installs (``func`` default)
take the parsed arguments and return the exit code.  Exit codes: 0 success / pass, 1 fail,
2 bad input, 3 geometrically unstable or aborted (docs/contracts.md).

Start-up: every command family is registered for every invocation (``--help`` lists them all), so
``register`` holds argparse definitions only and a command module imports nothing heavy at module
level (numpy, scipy, matplotlib, python-can, the campaign machinery); the handlers import what they
use.  ``tests/test_cli_startup.py`` checks that, ``benchmarks/bench_cli.py`` times it.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from bench.errors import BenchError, Undecided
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


class _VersionAction(argparse.Action):
    """``--version``: the installed package's version, looked up only when asked (importlib.metadata is slow)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            ver = version("isobench")
        except PackageNotFoundError:  # pragma: no cover - running from a source tree
            ver = "unknown"
        print(f"isobench {ver}")  # stdout, as argparse's own "version" action
        parser.exit(EXIT_OK)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every available command family."""
    parser = _Parser(prog="isobench", description="Test bench and identification suite for 6-DOF isolators")
    parser.add_argument("--version", action=_VersionAction, help="show the version and exit")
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
    except Undecided as exc:  # aborted, unstable, data too damaged to decide: not bad input
        print(f"isobench: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", file=sys.stderr)
        return EXIT_ABORTED
    except USER_ERRORS as exc:
        message = str(exc) or exc.__class__.__name__
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in message:
            message = f"{exc.filename}: {exc.strerror}"
        print(f"isobench: error: {message}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:  # a bench run says what it stopped and kept (bench.errors.SessionInterrupted)
        detail = str(exc).splitlines()[0] if str(exc) else ""
        print(f"isobench: {detail}" if detail.startswith("interrupted") else "isobench: interrupted", file=sys.stderr)
        return EXIT_ABORTED
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
