"""The bus itself: python-can's socketcan interface sends and receives on a kernel vcan."""

from __future__ import annotations

import can


def test_python_can_send_receive_with_kernel_filter(vcan: str) -> None:
    """Two sockets on vcan0: a frame sent on one arrives on the other, filtered in the kernel."""
    with (
        can.Bus(interface="socketcan", channel=vcan) as tx,
        can.Bus(
            interface="socketcan",
            channel=vcan,
            can_filters=[{"can_id": 0x0A0, "can_mask": 0x7FF, "extended": False}],
        ) as rx,
    ):
        tx.send(can.Message(arbitration_id=0x555, data=b"\x00" * 8, is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x0A0, data=bytes(range(8)), is_extended_id=False))
        msg = rx.recv(timeout=2.0)
        assert msg is not None, "no frame received on vcan0"
        assert msg.arbitration_id == 0x0A0  # 0x555 was filtered out by the kernel
        assert bytes(msg.data) == bytes(range(8))
        assert msg.channel == vcan
        assert rx.recv(timeout=0.1) is None
