"""Direct CDR decoding of the two message types the analysis reads most (a speed path).

rosbags' generic deserializer builds a message object per record; the
analysis needs only a record's label and its float64 data, and a command's
stamp, joint names and efforts. These functions read those fields straight
from the serialized bytes (XCDR1 plain CDR as rmw writes it, either byte
order) and return None for anything unexpected, so the caller falls back to
rosbags. Alignment is counted from the end of the 4-byte encapsulation header.
"""

from __future__ import annotations

import struct

import numpy as np
from numpy.typing import NDArray

from fjr_control.wire import stamp_ns

_U32 = {True: struct.Struct("<I"), False: struct.Struct(">I")}
_I32U32 = {True: struct.Struct("<iI"), False: struct.Struct(">iI")}
_F64 = {True: np.dtype("<f8"), False: np.dtype(">f8")}
_HEADER = 4


def _order(raw: bytes) -> bool | None:
    """True for little endian, False for big endian, None if not plain CDR."""
    if len(raw) < _HEADER or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    return raw[1] == 1


def _align(pos: int, size: int) -> int:
    rel = pos - _HEADER
    return pos + (-rel % size)


def _string(raw: bytes, pos: int, u32: struct.Struct) -> tuple[str, int]:
    pos = _align(pos, 4)
    (length,) = u32.unpack_from(raw, pos)
    pos += 4
    if length == 0 or pos + length > len(raw):
        raise ValueError("bad string")
    return raw[pos : pos + length - 1].decode(), pos + length


def _doubles(raw: bytes, pos: int, u32: struct.Struct, dtype: np.dtype[np.float64]) -> tuple[NDArray[np.float64], int]:
    pos = _align(pos, 4)
    (count,) = u32.unpack_from(raw, pos)
    pos = _align(pos + 4, 8) if count else pos + 4
    end = pos + 8 * count
    if end > len(raw):
        raise ValueError("bad sequence")
    return np.frombuffer(raw, dtype=dtype, count=count, offset=pos), end


def float64_multiarray(raw: bytes) -> tuple[str, NDArray[np.float64]] | None:
    """(label of dim[0], data) of a std_msgs/Float64MultiArray; None if not decodable here."""
    little = _order(raw)
    if little is None:
        return None
    u32 = _U32[little]
    try:
        (dims,) = u32.unpack_from(raw, _HEADER)
        if dims == 0:
            return None
        pos = _HEADER + 4
        label = ""
        for i in range(dims):
            text, pos = _string(raw, pos, u32)
            pos = _align(pos, 4) + 8  # size, stride
            if i == 0:
                label = text
        pos += 4  # data_offset
        data, _ = _doubles(raw, pos, u32, _F64[little])
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    return label, data


def joint_state(raw: bytes) -> tuple[int, list[str], NDArray[np.float64], NDArray[np.float64]] | None:
    """(stamp ns, names, positions, efforts) of a sensor_msgs/JointState; None if not decodable here."""
    little = _order(raw)
    if little is None:
        return None
    u32 = _U32[little]
    try:
        sec, nanosec = _I32U32[little].unpack_from(raw, _HEADER)
        _, pos = _string(raw, _HEADER + 8, u32)  # frame_id
        pos = _align(pos, 4)
        (count,) = u32.unpack_from(raw, pos)
        pos += 4
        names = []
        for _ in range(count):
            name, pos = _string(raw, pos, u32)
            names.append(name)
        dtype = _F64[little]
        position, pos = _doubles(raw, pos, u32, dtype)
        _, pos = _doubles(raw, pos, u32, dtype)  # velocity
        effort, _ = _doubles(raw, pos, u32, dtype)
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    return stamp_ns(sec, nanosec), names, position, effort
