"""TFRecord files of tf.train.Example records, read (and written, for fixtures) without TensorFlow.

Record framing: uint64 length, uint32 masked CRC-32C of the length, the bytes, uint32 masked CRC
of the bytes. Both CRCs are verified (the crc32c package, in the import extra), and a length is checked
against what is left of the file before it is read: random bytes or a file of another format give one
message instead of a gigabyte allocation, a truncated or corrupted file names the record. Example = Features{map<string, Feature>}; Feature = one of BytesList (1), FloatList (2),
Int64List (3); every list is field 1 of its message, floats and ints usually packed.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from vista_exp.errors import VistaError


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = result = 0
    while True:
        b = buf[i]
        i += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, i
        shift += 7


def _fields(buf: bytes) -> Iterator[tuple[int, int, bytes | int]]:
    """(field number, wire type, payload) of one protobuf message."""
    i, n = 0, len(buf)
    while i < n:
        key, i = _varint(buf, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _varint(buf, i)
            yield field, wire, v
        elif wire == 2:
            size, i = _varint(buf, i)
            yield field, wire, buf[i : i + size]
            i += size
        elif wire == 5:
            yield field, wire, buf[i : i + 4]
            i += 4
        elif wire == 1:
            yield field, wire, buf[i : i + 8]
            i += 8
        else:
            raise VistaError(f"unsupported protobuf wire type {wire}", "the file is not a tf.train.Example TFRecord")


def _feature(buf: bytes):
    for kind, _, payload in _fields(buf):
        if kind == 1:  # BytesList
            return [p for _, _, p in _fields(payload)]
        if kind == 2:  # FloatList: packed (wire 2) or one float per field (wire 5)
            out = []
            for _, wire, p in _fields(payload):
                out.extend(np.frombuffer(p, "<f4").tolist() if wire == 2 else struct.unpack("<f", p))
            return np.asarray(out, np.float32)
        if kind == 3:  # Int64List
            out = []
            for _, wire, p in _fields(payload):
                if wire == 2:
                    j = 0
                    while j < len(p):
                        v, j = _varint(p, j)
                        out.append(v - (1 << 64) if v >= 1 << 63 else v)
                else:
                    out.append(p - (1 << 64) if p >= 1 << 63 else p)
            return np.asarray(out, np.int64)
    return []


def parse_example(buf: bytes) -> dict:
    """tf.train.Example bytes -> {key: list[bytes] | float32 array | int64 array}."""
    out = {}
    for field, _, features in _fields(buf):
        if field != 1:
            continue
        for _, _, entry in _fields(features):
            key = value = None
            for f, _, p in _fields(entry):
                if f == 1:
                    key = p.decode()
                elif f == 2:
                    value = _feature(p)
            out[key] = value
    return out


def masked_crc(data: bytes) -> int:
    """TFRecord's masked CRC-32C: rotate right by 15 bits, add a constant (so CRCs of CRCs stay strong)."""
    crc = _crc32c()(data)
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _crc32c():
    try:
        import crc32c
    except ImportError as err:
        raise VistaError(
            "reading TFRecord files checks CRC-32C, which needs the crc32c package",
            "install the import extra: .venv/bin/pip install -e '.[import]'",
        ) from err
    return crc32c.crc32c


def read_records(path: str | Path) -> Iterator[bytes]:
    """Each record's bytes, after checking its framing (lengths against the file size, both CRCs)."""
    size = Path(path).stat().st_size
    redo = "the TFRecord file is damaged or truncated, or is not a TFRecord file: download or export it again"
    with open(path, "rb") as f:
        index = 0
        while True:
            at = f.tell()
            head = f.read(12)
            if not head:
                return
            if len(head) < 12:
                raise VistaError(f"'{path}' ends inside the header of record {index} (byte {at})", redo)
            length, length_crc = struct.unpack("<QI", head)
            if masked_crc(head[:8]) != length_crc:
                raise VistaError(f"record {index} of '{path}' (byte {at}) has a bad length checksum", redo)
            if length > size - at - 16:
                raise VistaError(f"record {index} of '{path}' declares {length} bytes, more than the file has left", redo)
            data = f.read(length)
            (data_crc,) = struct.unpack("<I", f.read(4))
            if masked_crc(data) != data_crc:
                raise VistaError(f"record {index} of '{path}' (byte {at}) has a bad data checksum", redo)
            yield data
            index += 1


# ---- writing (fixtures and round trips)


def _key(field: int, wire: int) -> bytes:
    return _enc_varint((field << 3) | wire)


def _enc_varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _len_field(field: int, payload: bytes) -> bytes:
    return _key(field, 2) + _enc_varint(len(payload)) + payload


def encode_example(features: dict) -> bytes:
    """{key: list[bytes] | float array | int array} -> tf.train.Example bytes."""
    entries = b""
    for key, value in features.items():
        if isinstance(value, (list, tuple)) and (not value or isinstance(value[0], bytes)):
            inner = _len_field(1, b"".join(_len_field(1, v) for v in value))
        else:
            arr = np.asarray(value)
            if arr.dtype.kind == "f":
                inner = _len_field(2, _len_field(1, arr.astype("<f4").tobytes()))
            else:
                inner = _len_field(3, _len_field(1, b"".join(_enc_varint(int(v) & ((1 << 64) - 1)) for v in arr.reshape(-1))))
        entries += _len_field(1, _len_field(1, key.encode()) + _len_field(2, inner))
    return _len_field(1, entries)


def write_records(path: str | Path, records: list[bytes]) -> None:
    with open(path, "wb") as f:
        for r in records:
            length = struct.pack("<Q", len(r))
            f.write(length + struct.pack("<I", masked_crc(length)) + r + struct.pack("<I", masked_crc(r)))
