"""The frames between a controller and the node at the plant: one table, authenticated.

Every datagram of ncsgs is one fixed-size, little-endian frame laid out by ``FIELDS``.  The
generated C encodes and decodes the same layout (``codegen/templates/node.c.j2`` renders its
offsets from this table), this module is the Python side, and ``byte_table`` is the layout as
docs/wire.md shows it.  The last field is a SipHash-2-4 MAC (Aumasson & Bernstein, 2012) of
every byte before it under a 128-bit pre-shared key: a frame that was forged, altered or made
under another key is refused.  The ``build`` field (the generated C's content key) refuses
frames of another plant, design or generator.

* a **sample** frame (node -> controller): the sample's sequence number k and instant t_k on
  the node's clock, y(t_k), and the acknowledgement of the newest command the node applied
  (``ACK``: its sequence number and the delay it saw), ``SAFE`` while the node applies its
  safe command;
* a **command** frame (controller -> node): the sample it answers (k and t_k, echoed) and u(k).

A frame that ``decode`` refuses raises ``FrameRejected`` carrying the reason's status code
(``ncsgs.codes``: ``E_FRAME_*``), checked in the order the generated C checks them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from .codes import Status
from .errors import FrameRejected, NcsgsValueError

#: the layout, in wire order: (name, struct code, C type, what it is)
FIELDS = (
    ("kind", "B", "uint8_t", "SAMPLE (1, node -> controller) or COMMAND (2, controller -> node)"),
    ("version", "B", "uint8_t", "the layout's version, VERSION"),
    ("flags", "H", "uint16_t", "sample: ACK (the acknowledgement fields hold), SAFE (the node "
                               "applies its safe command); command: 0"),
    ("build", "Q", "uint64_t", "the first 16 hex digits of the generated C's content key"),
    ("seq", "I", "uint32_t", "the sample's sequence number k (a command: the sample it answers)"),
    ("ack_seq", "I", "uint32_t", "sample: the sequence number of the newest command applied"),
    ("t_us", "Q", "uint64_t", "the sample's instant t_k on the node's clock in us (a command "
                              "echoes it)"),
    ("ack_delay_us", "I", "uint32_t", "sample: the delay the acknowledged command was applied "
                                      "with, in us"),
    ("value", "d", "double", "sample: y(t_k); command: u(k)"),
    ("mac", "Q", "uint64_t", "SipHash-2-4 of the bytes before it under the pre-shared key "
                             "(0 in an unauthenticated link)"),
)
VERSION = 1
SAMPLE, COMMAND = 1, 2
#: the sample frame's flags
ACK, SAFE = 0x1, 0x2
FORMAT = "<" + "".join(code for _, code, _, _ in FIELDS)
SIZE = struct.calcsize(FORMAT)
#: the bytes the MAC covers: all but itself
SIGNED = SIZE - 8
KEY_SIZE = 16
#: a value of magnitude 2^VALUE_EXPONENT or more is refused (beyond a float's range)
VALUE_EXPONENT = 127
_STRUCT = struct.Struct(FORMAT)
_MASK = (1 << 64) - 1


def offsets() -> list:
    """[(name, offset, size, C type, what it is)] of ``FIELDS``."""
    out, off = [], 0
    for name, code, ctype, doc in FIELDS:
        size = struct.calcsize("<" + code)
        out.append((name, off, size, ctype, doc))
        off += size
    return out


def byte_table() -> str:
    """The layout as a Markdown table (docs/wire.md carries it; a test holds them equal)."""
    rows = ["| bytes | field | type | meaning |", "|---|---|---|---|"]
    rows += [f"| {off}..{off + size - 1} | `{name}` | `{ctype}` | {doc} |"
             for name, off, size, ctype, doc in offsets()]
    return "\n".join(rows) + "\n"


@dataclass(frozen=True)
class Frame:
    """A decoded frame: the fields of ``FIELDS`` but the version and the MAC."""

    kind: int
    flags: int
    build: int
    seq: int
    ack_seq: int
    t_us: int
    ack_delay_us: int
    value: float


def _sipround(v0, v1, v2, v3):
    m = _MASK
    v0 = (v0 + v1) & m
    v1 = ((v1 << 13) | (v1 >> 51)) & m ^ v0
    v0 = ((v0 << 32) | (v0 >> 32)) & m
    v2 = (v2 + v3) & m
    v3 = ((v3 << 16) | (v3 >> 48)) & m ^ v2
    v0 = (v0 + v3) & m
    v3 = ((v3 << 21) | (v3 >> 43)) & m ^ v0
    v2 = (v2 + v1) & m
    v1 = ((v1 << 17) | (v1 >> 47)) & m ^ v2
    v2 = ((v2 << 32) | (v2 >> 32)) & m
    return v0, v1, v2, v3


def siphash24(key: bytes, data: bytes) -> int:
    """SipHash-2-4 of ``data`` under the 16-byte ``key``, as a 64-bit integer (the reference
    algorithm; tests/test_wire.py checks it against the published vectors).

    Parameters
    ----------
    key : bytes, length 16
    data : bytes

    Returns
    -------
    int
    """
    if len(key) != KEY_SIZE:
        raise NcsgsValueError(f"key must be {KEY_SIZE} bytes, got {len(key)}")
    k0, k1 = struct.unpack("<QQ", key)
    v0, v1 = k0 ^ 0x736F6D6570736575, k1 ^ 0x646F72616E646F6D
    v2, v3 = k0 ^ 0x6C7967656E657261, k1 ^ 0x7465646279746573
    n = len(data)
    words = list(struct.unpack_from(f"<{n // 8}Q", data))
    words.append(int.from_bytes(data[n - n % 8:] + bytes(7 - n % 8) + bytes([n & 0xFF]), "little"))
    for m in words:
        v3 ^= m
        v0, v1, v2, v3 = _sipround(*_sipround(v0, v1, v2, v3))
        v0 ^= m
    v2 ^= 0xFF
    for _ in range(4):
        v0, v1, v2, v3 = _sipround(v0, v1, v2, v3)
    return v0 ^ v1 ^ v2 ^ v3


def build_of(source_key: str) -> int:
    """The ``build`` field of a generated C: the first 16 hex digits of its content key."""
    return int(source_key[:16], 16)


def check_key(key) -> bytes | None:
    """``key`` as 16 bytes (None: an unauthenticated link), or ``NcsgsValueError``."""
    if key is None:
        return None
    if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_SIZE:
        raise NcsgsValueError(f"key must be {KEY_SIZE} bytes (or None for an unauthenticated "
                              f"link), got {key!r:.40}")
    return bytes(key)


def read_key(path) -> bytes:
    """The 16-byte key in the file ``path``: 16 raw bytes, or 32 hex digits (spaces and line
    ends ignored), as docs/wire.md says how to make one.

    Raises
    ------
    NcsgsValueError
        If the file cannot be read or holds anything else.
    """
    try:
        data = open(path, "rb").read()
    except OSError as exc:
        raise NcsgsValueError(f"key file {path}: {exc.strerror}") from None
    if len(data) == KEY_SIZE:
        return data
    text = b"".join(data.split())
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_SIZE:
        raise NcsgsValueError(f"key file {path}: expected {KEY_SIZE} bytes or "
                              f"{2 * KEY_SIZE} hex digits, got {len(data)} bytes")
    return key


def encode(key: bytes | None, kind: int, build: int, seq: int, t_us: int, value: float,
           flags: int = 0, ack_seq: int = 0, ack_delay_us: int = 0) -> bytes:
    """One frame of ``SIZE`` bytes, its MAC under ``key`` (None: 0, an unauthenticated link).

    Raises
    ------
    NcsgsValueError
        If a field does not fit its type.
    """
    try:
        body = _STRUCT.pack(kind, VERSION, flags, build, seq, ack_seq, t_us, ack_delay_us,
                            value, 0)[:SIGNED]
    except struct.error as exc:
        raise NcsgsValueError(f"a frame field does not fit: {exc}") from None
    mac = 0 if key is None else siphash24(key, body)
    return body + struct.pack("<Q", mac)


def decode(key: bytes | None, data: bytes, build: int, kind: int) -> Frame:
    """The frame of ``kind`` in ``data``, or ``FrameRejected``.

    The checks, in the generated C's order: the size, the version, the MAC (``key`` None: not
    checked), the kind, the build, a finite value.  What a frame's sequence numbers and time
    stamps mean is the receiver's to check (``runtime.node``; the controller side keeps its own
    replay window).

    Returns
    -------
    Frame
    """
    if len(data) != SIZE:
        raise FrameRejected(Status.E_FRAME_SIZE, f"a frame is {SIZE} bytes, got {len(data)}")
    k, version, flags, b, seq, ack_seq, t_us, ack_delay_us, value, mac = _STRUCT.unpack(data)
    if version != VERSION:
        raise FrameRejected(Status.E_FRAME_VERSION, f"frame version {version}, expected {VERSION}")
    if key is not None and mac != siphash24(key, data[:SIGNED]):
        raise FrameRejected(Status.E_FRAME_MAC, "the frame's MAC does not verify")
    if k != kind:
        raise FrameRejected(Status.E_FRAME_KIND, f"frame kind {k}, expected {kind}")
    if b != build:
        raise FrameRejected(Status.E_FRAME_BUILD, f"frame of build {b:016x}, expected {build:016x}")
    if not (math.isfinite(value) and abs(value) < 2.0 ** VALUE_EXPONENT):
        raise FrameRejected(Status.E_FRAME_VALUE, f"the frame's value is {value!r}")
    return Frame(k, flags, b, seq, ack_seq, t_us, ack_delay_us, value)


def peek(data: bytes):
    """(kind, seq) of a frame, unchecked: what a network in between may read (None when it is
    not the size of a frame)."""
    if len(data) != SIZE:
        return None
    kind, _, _, _, seq = struct.unpack_from("<BBHQI", data)
    return kind, seq
