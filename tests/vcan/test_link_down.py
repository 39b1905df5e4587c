"""A sender sees a clear error when vcan0 goes down under it, and works again once it is up.

Measured kernel behaviour this pins down: taking the link down also leaves one pending ENETDOWN
on every other socket bound to it, so a receiver's next ``recv()`` raises ``CanOperationError``
("Error receiving: Network is down") exactly once, and then works again.
"""

from __future__ import annotations

import errno
import threading
import time

import can
import pytest
from conftest import OpenBus
from vcan_helpers import can_admin, ip

pytestmark = pytest.mark.vcan


def test_link_down_gives_clear_error_then_recovers(open_bus: OpenBus) -> None:
    if not can_admin():
        pytest.skip("needs root to take vcan0 down (vcan-run's guest is root)")
    tx = open_bus("vcan0")
    rx = open_bus("vcan0")
    errors: list[can.CanOperationError] = []
    sent = 0
    stop = threading.Event()

    def sender() -> None:
        nonlocal sent
        while not stop.is_set():
            try:
                tx.send(can.Message(arbitration_id=0x55, is_extended_id=False, data=[sent % 256]))
                sent += 1
            except can.CanOperationError as e:
                errors.append(e)
                return
            time.sleep(0.001)

    thread = threading.Thread(target=sender)
    thread.start()
    try:
        time.sleep(0.2)
        assert sent > 0 and not errors
        ip("link", "set", "down", "dev", "vcan0")
        thread.join(timeout=5)
        assert not thread.is_alive(), "sender did not notice vcan0 going down"
    finally:
        stop.set()
        thread.join()
        ip("link", "set", "up", "dev", "vcan0")
    assert len(errors) == 1
    err = errors[0]
    assert err.error_code == errno.ENETDOWN
    assert "Network is down" in str(err) and "transmit" in str(err).lower()
    rx_errors = []
    for _ in range(3):
        try:
            while rx.recv(timeout=0.05) is not None:
                pass
            break
        except can.CanOperationError as e:
            rx_errors.append(e)
    assert [e.error_code for e in rx_errors] == [errno.ENETDOWN]
    assert "Error receiving: Network is down" in str(rx_errors[0])
    # back up: the same buses work again (the sender may hold one pending ENETDOWN too)
    up = can.Message(arbitration_id=0x56, is_extended_id=False, data=b"up")
    try:
        tx.send(up)
    except can.CanOperationError as e:
        assert e.error_code == errno.ENETDOWN
        tx.send(up)
    back = rx.recv(timeout=1.0)
    assert back is not None and back.arbitration_id == 0x56 and bytes(back.data) == b"up"


def test_opening_a_missing_interface_names_it_and_the_fix() -> None:
    from bridge.bus import open_bus
    from bridge.errors import BusOpenError

    with pytest.raises(BusOpenError) as info:
        open_bus(interface="socketcan", channel="vcan9")
    text = str(info.value)
    assert "vcan9" in text and "\n" not in text
    assert "ip link add" in text  # the fix: create the interface
