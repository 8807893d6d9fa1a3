"""Shared fixtures: the paper isolator, the external data folder, the hardware marker."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.sim.bridge import LocalBridge
from ident.model.isolator_file import IsolatorSpec, load_isolator

REPO_ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--hardware", nargs="?", const=True, default=None, metavar="BENCH.toml",
                     help="run tests marked 'hardware' against real CAN devices; with a bench file, the "
                          "hardware-in-the-loop tests (tests/test_hil_*.py) talk to the devices of that file "
                          "instead of a served simulation")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs real hardware (run with --hardware)")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def hardware_bench(request: pytest.FixtureRequest) -> Path | None:
    """The real bench file given with ``--hardware FILE`` (None: the tests serve a simulation)."""
    value = request.config.getoption("--hardware")
    return Path(value).resolve() if isinstance(value, str) else None


@pytest.fixture(scope="session")
def paper_spec() -> IsolatorSpec:
    """The shipped paper isolator description."""
    return load_isolator()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` beside the repository; skips the test when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"external data folder {SHARED_DATA} is absent")
    return SHARED_DATA


@pytest.fixture
def bridge(tmp_path: Path) -> Iterator[LocalBridge]:
    """The python-can-remote server on a free loopback port (the HIL tests' bus), at raised priority."""
    from hil_processes import prioritise

    with LocalBridge(log=tmp_path / "bridge.log") as b:
        assert b.process is not None
        prioritise(b.process.pid)
        yield b
