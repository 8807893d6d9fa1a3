"""The served devices' host watchdog counts each host heartbeat from when it reached them.

A served bench reads its bus between steps; when its process is busy (other jobs on the computer) one
step covers a long stretch, and the host's heartbeats wait in its queue meanwhile.  With
:class:`bench.sim.serve.ReceiptClock` they count from their arrival (the interface's timestamp), so such a
stall does not raise ``HOST_HEARTBEAT_LOST``, while a real silence of the host still does, at its deadline.
Real CAN frames on a python-can virtual channel; the host's drivers command the simulated shaker.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import can
import pytest

from bench.config import load_bench_config
from bench.sim.clock import VirtualClock
from bench.sim.devices import SimulatedBench
from bench.sim.devices.drives import HOST_WATCHDOG_S
from bench.sim.serve import ReceiptClock
from drivers.can.device import HostHeartbeat
from drivers.can.network import CanNetwork
from drivers.can.shaker import ShakerController
from ident.model.isolator_file import load_isolator

SIM_BENCH = "procedures/benches/sim.toml"


class Rig:
    """A simulated bench and the host's network on one virtual channel, the shaker sweeping."""

    def __init__(self, receipt: bool) -> None:
        cfg = load_bench_config(SIM_BENCH)
        channel = f"watchdog-{uuid.uuid4().hex[:8]}"
        self.sim = SimulatedBench(cfg, load_isolator(cfg.sim.isolator).isolator, seed=3, channel=channel)
        if receipt:
            self.sim.receipt_time = ReceiptClock()
        self.clock = VirtualClock(0.01)
        self.clock.add_ticker(self.sim.advance_to)
        # the host's frames keep the bench time CanNetwork stamps them with: the interface's timestamp
        self.bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True,
                           protocol=can.CanProtocol.CAN_FD)
        self.net = CanNetwork(self.bus, self.clock, owns_bus=True)
        self.hb = HostHeartbeat(self.net, cfg.timing.heartbeat_period_s)
        self.net.add_poll_hook(self.hb.tick)
        self.shaker = ShakerController(self.net, ack_timeout_s=cfg.timing.ack_timeout_s, retries=cfg.timing.retries,
                                       heartbeat_period_s=cfg.timing.heartbeat_period_s)
        self.net.run_for(0.3)
        self.shaker.command("ENABLE")
        self.shaker.sine_sweep("Tx", 5.0, 10.0, 2.0, "1mm")
        self.net.run_for(1.0)
        assert self.sim.shaker is not None and self.sim.shaker.running(self.sim.t)

    def heartbeats_then_step(self, until_s: float, last_hb_s: float) -> float:
        """Queue host heartbeats stamped every 50 ms up to ``last_hb_s``, then advance the devices in one step."""
        t = self.sim.t
        codec = self.net.codec
        k = 0
        while (th := t + 0.05 * (k + 1)) <= last_hb_s + 1e-9:
            msg = codec.encode("HOST_HEARTBEAT", {"State": "ONLINE", "Counter": k % 256, "Uptime": 0})
            msg.timestamp = th
            self.bus.send(msg)
            k += 1
        self.sim.advance_to(until_s)
        return t + 0.05 * k

    def alarms(self) -> list[float]:
        return [t for t, m in self.sim.events if "HOST_HEARTBEAT_LOST" in m]

    def close(self) -> None:
        self.net.close()
        self.sim.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig(receipt=True)
    yield r
    r.close()


def test_a_stalled_step_with_heartbeats_queued_raises_no_alarm(rig: Rig) -> None:
    t0 = rig.sim.t
    rig.heartbeats_then_step(t0 + 0.8, last_hb_s=t0 + 0.78)   # one 0.8 s step; the host never fell silent
    assert rig.alarms() == []
    assert rig.sim.shaker is not None and rig.sim.shaker.running(rig.sim.t)
    # counted from its stamp plus the least delay seen (at most one 10 ms step of the virtual clock)
    hb = rig.sim.shaker.host_heartbeat_s
    assert hb is not None and t0 + 0.75 - 1e-9 <= hb <= t0 + 0.76 + 1e-9


def test_a_silent_host_within_a_long_step_raises_the_alarm_at_its_deadline(rig: Rig) -> None:
    t0 = rig.sim.t
    last = rig.heartbeats_then_step(t0 + 1.5, last_hb_s=t0 + 0.2)   # heartbeats stop 0.2 s into a 1.5 s step
    alarms = rig.alarms()
    assert len(alarms) == 1, alarms
    assert last + HOST_WATCHDOG_S - 1e-9 <= alarms[0] <= last + 0.01 + HOST_WATCHDOG_S + 1e-9, (alarms, last)


def test_without_receipt_times_the_stall_alone_raised_the_alarm() -> None:
    """What the devices did before: every queued heartbeat counted from the start of the step."""
    r = Rig(receipt=False)
    try:
        t0 = r.sim.t
        r.heartbeats_then_step(t0 + 0.8, last_hb_s=t0 + 0.78)
        assert len(r.alarms()) == 1
    finally:
        r.close()
