"""Test helper shared by the protocol, service and vcan tests."""

from __future__ import annotations

from cantools.autosar.end_to_end import compute_profile2_crc

from protocol.codec import PssCodec


def with_crc(codec: PssCodec, frame_id: int, payload: bytes) -> bytes:
    """Give a hand-made payload the right Profile 2 CRC, so only its content is wrong.

    The CRC comes from cantools (the reference), not from the codec under test.
    """
    spec = codec.database.lookup(frame_id)
    data = bytearray(payload)
    crc = compute_profile2_crc(bytes(data), spec.data_ids[data[1] & 0x0F])
    assert crc is not None
    data[0] = crc
    return bytes(data)
