"""A session's CAN traffic, recorded through the host CAN port with python-can's
writers, replays with python-can's LogReader frame for frame."""

import can
import pytest

from firmware.epos2.client import DONE
from tests.support.epos2_rig import Rig


class _Tee(can.Listener):
    """Forwards each frame to a python-can writer and keeps it (this test's seam)."""

    def __init__(self, writer):
        self.writer = writer
        self.frames = []

    def on_message_received(self, msg):
        self.frames.append((msg.arbitration_id, bytes(msg.data), msg.is_rx))
        self.writer.on_message_received(msg)

    def stop(self):
        self.writer.stop()


@pytest.mark.parametrize("suffix", [".asc", ".log"])
def test_session_log_replays_with_the_same_frames(tmp_path, suffix):
    path = tmp_path / ("session" + suffix)
    tee = _Tee(can.Logger(str(path)))
    rig = Rig(recorder=tee)
    received_by_drive = []
    recv = rig.transport.recv_frames

    def spy():
        frames = recv()
        received_by_drive.extend(frames)
        return frames

    rig.transport.recv_frames = spy
    try:
        assert rig.commission() == DONE
        rig.run(30, 800)
    finally:
        rig.close()  # stops the writer: the file is complete
    # what the client sent is exactly what the drive received
    sent = [(i, d) for i, d, rx in tee.frames if not rx]
    assert sent == received_by_drive
    assert any(i == 0x181 for i, d, rx in tee.frames if rx)  # TPDO1 from the drive
    replayed = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(path))]
    assert replayed == [(i, d) for i, d, rx in tee.frames]
    assert len(replayed) > 100
    # and the replay can be put back on a bus
    with can.Bus(interface="virtual", channel="replay" + suffix) as tx, can.Bus(
        interface="virtual", channel="replay" + suffix
    ) as rx:
        for m in can.LogReader(str(path)):
            tx.send(m)
        back = []
        m = rx.recv(0)
        while m is not None:
            back.append((m.arbitration_id, bytes(m.data)))
            m = rx.recv(0)
    assert back == replayed
