"""Bench files for the real buses: the shipped remote bench and every ``[bus]`` example of docs/can-bench.md."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import can
import pytest

from bench.config import load_bench_config, parse_bench_config
from bench.sim.bridge import LocalBridge
from bench.sim.devices.sender import BusSender

ROOT = Path(__file__).resolve().parent.parent
SIM = ROOT / "procedures" / "benches" / "sim.toml"
DOC = ROOT / "docs" / "can-bench.md"


def test_remote_bench_is_the_sim_bench_on_the_bridge() -> None:
    remote, sim = load_bench_config(ROOT / "procedures" / "benches" / "remote.toml"), load_bench_config(SIM)
    assert remote.bus.interface == "remote" and remote.bus.channel.startswith("ws://127.0.0.1:")
    assert [s.as_json() for s in remote.sensors] == [s.as_json() for s in sim.sensors]
    assert remote.timing == sim.timing and remote.bus.fd and remote.sim.isolator == sim.sim.isolator
    assert "bitrate" not in remote.bus.kwargs()   # the bridge's server opens its own bus


def _doc_bus_tables() -> list[dict[str, object]]:
    blocks = re.findall(r"```toml\n(.*?)```", DOC.read_text(encoding="utf-8"), flags=re.S)
    return [tomllib.loads(b)["bus"] for b in blocks if b.lstrip().startswith("[bus]")]


@pytest.mark.parametrize("interface", ["remote", "socketcan", "pcan", "kvaser"])
def test_documented_bus_tables_parse(interface: str) -> None:
    tables = [t for t in _doc_bus_tables() if t["interface"] == interface]
    assert tables, f"docs/can-bench.md has no [bus] example for {interface}"
    data = tomllib.loads(SIM.read_text(encoding="utf-8"))
    data["bus"] = tables[0]
    cfg = parse_bench_config(data, str(DOC), base_dir=SIM.parent)
    kw = cfg.bus.kwargs()
    assert kw["interface"] == interface and kw["fd"] is True
    if interface == "pcan":
        assert kw["f_clock_mhz"] == 80 and 80 / (kw["nom_brp"] * (1 + kw["nom_tseg1"] + kw["nom_tseg2"])) == 1.0
        assert 80 / (kw["data_brp"] * (1 + kw["data_tseg1"] + kw["data_tseg2"])) == 5.0


def test_bus_options_must_be_scalars() -> None:
    data = tomllib.loads(SIM.read_text(encoding="utf-8"))
    data["bus"]["options"] = {"f_clock_mhz": [80]}
    with pytest.raises(Exception, match="f_clock_mhz"):
        parse_bench_config(data, "x.toml", base_dir=SIM.parent)


def test_bus_sender_counts_what_it_sends_through_the_bridge() -> None:
    with LocalBridge() as bridge:
        rx = can.Bus(interface="remote", channel=bridge.url, fd=True)
        sender = BusSender(can.Bus(interface="remote", channel=bridge.url, fd=True))
        msgs = [can.Message(arbitration_id=0x201 + i % 2, data=bytes([i]) * 64, is_fd=True, bitrate_switch=True,
                            is_extended_id=False) for i in range(50)]
        sender.send_many(msgs)
        got = [rx.recv(2.0) for _ in msgs]
        sender.shutdown()
        sender.shutdown()   # idempotent
        rx.shutdown()
    assert [bytes(m.data) for m in got if m is not None] == [bytes(m.data) for m in msgs]
    assert all(m is not None and m.is_fd and m.bitrate_switch for m in got)
    assert sender.sent == {0x201: 25, 0x202: 25}
