"""The host link's stop features (protocol 1.2) against the in-test driver of
test_protocol_link.py: a replacement of samples already sent, ESTOP ahead of everything queued,
and a port that closes (EOF/EIO) noticed by the failing read, not by the link timeout."""
from __future__ import annotations

import os

import numpy as np
import pytest

from motor_driver_bridge.device_side import open_pty
from motor_driver_bridge.link import LINK_LOST, Link, LinkError, LinkSettings
from motor_driver_bridge.protocol import Fault, HeaderFlag, SetpointBlock, State
from test_protocol_link import INTERVAL, QUIET, WAIT, events_until, rig, start_streaming, wait_for  # noqa: F401

SLOW_TIMEOUT = LinkSettings(retransmit_timeout_s=0.03, heartbeat_interval_s=0.02, link_timeout_s=30.0,
                            command_timeout_s=2.0)


def test_a_replacement_supersedes_what_was_sent_even_with_blocks_lost_on_the_way(rig):
    link, responder = rig(QUIET)
    start_streaming(link)
    lost = {124, 186}            # two blocks after the replacement's start never arrive
    responder.lose_incoming = lambda c: isinstance(c.message, SetpointBlock) and c.message.start_index in lost \
        and not c.message.replace
    k = np.arange(400)
    epoch = link.driver_time_us() + 2_000_000
    link.send_setpoints(0, epoch, INTERVAL, k * 1e-3, np.ones(400), np.zeros(400), end_of_stream=True)
    wait_for(lambda: any(name == "SetpointBlock" and seq for seq, _, name in responder.seen[-1:]))
    rest = np.full(80, 0.1)
    futures = link.send_setpoints(100, epoch + 100 * INTERVAL, INTERVAL, rest, np.zeros(80), np.zeros(80),
                                  end_of_stream=True, replace=True)
    assert [future.result(WAIT) for future in futures][-1] == 180   # each block confirmed held
    held = responder.held()
    assert [s.index for s in held] == list(range(180))            # in order, none twice, none of the old
    assert np.array_equal([s.position for s in held], np.concatenate([k[:100] * 1e-3, rest]))
    assert held[-1].final
    sent_blocks = [name for _, _, name in responder.seen if name == "SetpointBlock"]
    assert len(sent_blocks) < 20              # the withdrawn blocks were not retransmitted for ever


def test_a_replacement_of_samples_already_due_is_refused_before_it_is_sent(rig):
    link, responder = rig(QUIET)
    start_streaming(link)
    epoch = link.driver_time_us() + 200_000
    link.send_setpoints(0, epoch, INTERVAL, np.zeros(1000), np.zeros(1000), np.zeros(1000))
    wait_for(lambda: link.driver_time_us() > epoch + 50_000)
    with pytest.raises(LinkError, match="due already"):
        link.send_setpoints(10, epoch + 10 * INTERVAL, INTERVAL, np.zeros(5), np.zeros(5), np.zeros(5),
                            replace=True)
    with pytest.raises(LinkError, match="at or before"):
        link.send_setpoints(1001, epoch + 1001 * INTERVAL, INTERVAL, np.zeros(5), np.zeros(5), np.zeros(5),
                            replace=True)


def test_estop_drops_the_stream_and_the_driver_holds_until_cleared(rig):
    link, responder = rig(QUIET)
    start_streaming(link)
    epoch = link.driver_time_us() + 1_000_000
    blocks = link.send_setpoints(0, epoch, INTERVAL, np.zeros(600), np.zeros(600), np.zeros(600))
    ack = link.emergency_stop().result(WAIT)
    assert ack.state == State.HOLDING and ack.faults & Fault.EMERGENCY_STOP and ack.next_sample == 0
    assert all(f.done() for f in blocks)
    assert link.enable().exception(WAIT) is not None                 # FAULT_ACTIVE until cleared
    assert link.clear_faults().result(WAIT).state == State.IDLE


def test_a_closed_port_is_a_lost_link_at_once_not_after_the_timeout():
    pair = open_pty()
    link = Link.open(pair.path, settings=SLOW_TIMEOUT)
    try:
        os.close(pair.slave_fd)
        os.close(pair.master_fd)      # the driver's end goes away: the host's reads fail (EIO)
        lost = events_until(link, LINK_LOST, timeout=5.0)[-1]
        assert "port closed" in str(lost.detail)                # by the read, 30 s before any timeout
        assert not link.alive
    finally:
        link.close()


def test_a_lost_replacement_is_resent_before_anything_after_it_and_nothing_confirms_it_meanwhile(rig):
    link, responder = rig(QUIET)
    start_streaming(link)
    # the replacement's first transmission is lost: the driver still holds the old samples,
    # and its ACKs (next_sample 400) must not confirm the replacement or what follows it
    responder.lose_incoming = lambda c: (isinstance(c.message, SetpointBlock) and c.message.replace
                                         and not c.flags & HeaderFlag.RETRANSMIT)
    k = np.arange(400)
    epoch = link.driver_time_us() + 2_000_000
    link.send_setpoints(0, epoch, INTERVAL, k * 1e-3, np.ones(400), np.zeros(400), end_of_stream=True)
    wait_for(lambda: link.next_sample == 400)
    rest = np.full(100, 0.05)
    futures = link.send_setpoints(50, epoch + 50 * INTERVAL, INTERVAL, rest, np.zeros(100), np.zeros(100),
                                  end_of_stream=True, replace=True)
    assert [future.result(WAIT) for future in futures][-1] == 150
    held = responder.held()
    assert np.array_equal([s.position for s in held], np.concatenate([k[:50] * 1e-3, rest]))
    replacements = [flags for _, flags, name in responder.seen if name == "SetpointBlock"][-3:]
    assert replacements[0] == 0 and replacements[1] & HeaderFlag.RETRANSMIT     # lost, then resent first
