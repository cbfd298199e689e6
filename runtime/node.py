"""The node at the plant and the controller's link: the generated C, and the node's twin.

The generated ``ncsgs_<p>_node.c`` is the node the certificates assume (``Design.actuator``):
it takes the samples, refuses every frame that is not a fresh, authentic command of its build,
applies each accepted command on arrival or from the NDC's buffer, acknowledges the delay
it saw and falls back to the plant's safe command when the commands stop.

* ``Node`` and ``Link`` run that C through a ``Library`` (the UDP loop's plant and controller);
* ``NodeTwin`` is the same logic in Python, integer for integer, which the simulator runs
  (tests/test_wire.py holds it equal to the C, frame for frame, on random event sequences).

Times are the node's clock in integer microseconds.  A refused frame is data, not a fault:
``receive`` returns its reason (an ``E_FRAME_*`` status, counted in ``rejected``); misuse (a
time stamp that goes back, a NaN sample) raises the status's ``ValueError``.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

from ncsgs import wire
from ncsgs.codes import REASONS, Status
from ncsgs.errors import FrameRejected, NcsgsValueError

from .status import by_name, check

#: the options of node_init / link_init
UNAUTHENTICATED = 0x1


@dataclass(frozen=True)
class NodeDesign:
    """The node of one design, as the model card gives it."""

    name: str
    index: int
    buffer: int
    deadline_us: int
    acknowledges: bool
    certified_us: int       # the latest delay the design's certificate covers


class NodeCard:
    """The node's constants from a model card (``card['node']``)."""

    def __init__(self, card: dict):
        node = card["node"]
        self.prefix = card["prefix"]
        self.period_us = int(node["period_us"])
        self.safe_u = float(node["safe_u"])
        self.safe_after = int(node["safe_after"])
        self.history = int(node["history"])
        self.pending = int(node["pending"])
        self.build = int(node["build"])
        self.u_range = tuple(card["u_range"])
        self.designs = {d["name"]: NodeDesign(d["name"], d["index"], d["buffer"],
                                              d["deadline_us"], d["acknowledges"],
                                              d["certified_us"])
                        for d in node["designs"]}

    def design(self, design) -> NodeDesign:
        return by_name(self.designs, design, " (a design with a step function)")

    def reach(self, design) -> int:
        """The latest delay a command of ``design`` is applied with, in samples (its deadline:
        1, or d behind a buffer or hold)."""
        return max(1, round(self.design(design).deadline_us / self.period_us))


def _key(key, unauthenticated):
    """The key as bytes, refusing a missing key unless the link is said to be unauthenticated."""
    if unauthenticated:
        if key is not None:
            raise NcsgsValueError("an unauthenticated link takes no key (key=None)")
        return None
    if key is None:
        raise NcsgsValueError("key is required (16 bytes); pass unauthenticated=True for "
                              "frames without a MAC")
    return wire.check_key(key)


def reason(status) -> str:
    """The short name of a refusal: ``Status.E_FRAME_MAC`` -> ``'mac'``."""
    return Status(status).name[len("E_FRAME_"):].lower()


def counts_by_reason(values) -> dict:
    """{reason's short name: count} of refusal counters in ``REASONS`` order (the node's and
    the link's ``rejected``, in that order too)."""
    return {reason(r): int(v) for r, v in zip(REASONS, values)}


class NodeTwin:
    """The generated node in Python (``templates/node.c.j2``, line for line).

    Parameters
    ----------
    card : NodeCard
    design : str or Design
        A design with a step function: its node (buffer, deadline).
    u0 : float
        The command in force until the first is applied.
    key : bytes, optional
        The 16-byte pre-shared key (required unless ``unauthenticated``).
    safe_after : int, optional
        Samples in a row without an accepted command before the safe command (0: never;
        default the card's).
    unauthenticated : bool
        Frames without a MAC (only where the link is trusted: the simulator).
    buffer, deadline_us : int, optional
        Another node than the design's (a replay applies each command when it was applied:
        buffer 0; ``Faults(late_policy='apply')`` models an actuator that applies late ones).
    """

    def __init__(self, card: NodeCard, design, u0, key=None, safe_after=None,
                 unauthenticated=False, buffer=None, deadline_us=None):
        d = card.design(design)
        if not math.isfinite(u0):
            raise NcsgsValueError(f"u0 must be finite, got {u0!r}")
        self.card, self.key = card, _key(key, unauthenticated)
        self.buffer = d.buffer if buffer is None else int(buffer)
        self.deadline_us = d.deadline_us if deadline_us is None else int(deadline_us)
        self.certified_us = d.certified_us
        self.safe_after = card.safe_after if safe_after is None else int(safe_after)
        if self.safe_after < 0:
            raise NcsgsValueError(f"safe_after must be >= 0 samples, got {safe_after!r}")
        self.u, self.t_last = float(u0), 0
        self.t_sample = [0] * card.history
        self.pending = []               # [(seq, delay_us, due_us, u)], in due order
        self.samples = self.accepted = self.applied_seq = self.applied_delay_us = self.silent = 0
        self.seen = 0                   # bit i: command accepted - 1 - i was accepted
        self.safe = False
        #: commands accepted with a delay beyond the design's certified range
        self.uncertified = 0
        self._rejected = [0] * len(REASONS)

    @property
    def rejected(self) -> dict:
        """{reason ('size', 'version', 'mac', ... as ``reason``): frames refused for it}."""
        return counts_by_reason(self._rejected)

    def _advance(self, t):
        while self.pending and self.pending[0][2] <= t:
            seq, delay, _, u = self.pending.pop(0)
            self.u, self.applied_seq, self.applied_delay_us, self.safe = u, seq + 1, delay, False
        self.t_last = max(self.t_last, t)

    def _refuse(self, status):
        self._rejected[Status.E_FRAME_SIZE - status] += 1
        return int(status)

    def sample(self, t_us: int, y: float):
        """Take y at ``t_us``: (status, the sample frame)."""
        if not math.isfinite(y):
            check(Status.E_NONFINITE, f"{self.card.prefix}_node_sample", {"y": y}, {})
        h = self.card.history
        if (t_us < self.t_last or self.samples == 2**32 - 1
                or (self.samples > 0 and t_us <= self.t_sample[(self.samples - 1) % h])):
            raise_time("node_sample", t_us, self.t_last)
        self._advance(t_us)
        self.silent = min(self.silent + 1, 2**32 - 1)
        if self.safe_after > 0 and self.silent > self.safe_after and not self.safe:
            self.safe, self.u, self.applied_seq, self.pending = True, self.card.safe_u, 0, []
        flags = (wire.ACK if self.applied_seq else 0) | (wire.SAFE if self.safe else 0)
        frame = wire.encode(self.key, wire.SAMPLE, self.card.build, self.samples, t_us, y, flags,
                            self.applied_seq - 1 if self.applied_seq else 0,
                            self.applied_delay_us if self.applied_seq else 0)
        self.t_sample[self.samples % h] = t_us
        self.samples += 1
        return (Status.SAFE if self.safe else Status.OK), frame

    def receive(self, data: bytes, t_us: int) -> int:
        """A datagram arrived at ``t_us``: 0 (accepted), ``Status.UNCERTIFIED`` (accepted with a
        delay beyond the design's certified range, counted in ``uncertified``) or the reason it
        was refused."""
        if t_us < self.t_last:
            raise_time("node_receive", t_us, self.t_last)
        self._advance(t_us)
        try:
            f = wire.decode(self.key, data, self.card.build, wire.COMMAND)
        except FrameRejected as exc:
            return self._refuse(exc.status)
        lo, hi = self.card.u_range
        if not lo <= f.value <= hi:
            return self._refuse(Status.E_FRAME_VALUE)
        if f.seq >= self.samples:
            return self._refuse(Status.E_FRAME_FUTURE)
        if self.samples - f.seq > self.card.history or not self._fresh(f.seq):
            return self._refuse(Status.E_FRAME_STALE)
        t_k = self.t_sample[f.seq % self.card.history]
        if f.t_us != t_k:
            return self._refuse(Status.E_FRAME_TIME)
        if t_us - t_k > self.deadline_us:
            return self._refuse(Status.E_FRAME_LATE)
        if len(self.pending) >= self.card.pending:
            return self._refuse(Status.E_FRAME_STALE)
        due = max(t_us, t_k + self.buffer * self.card.period_us)   # on arrival, not before
        self.pending.append((f.seq, due - t_k, due, f.value))
        self.pending.sort()          # in due order: the due instants grow with k
        if f.seq >= self.accepted:
            shift = f.seq + 1 - self.accepted
            self.seen = ((self.seen << shift) & 0xFFFFFFFF if shift < 32 else 0) | 1
            self.accepted = f.seq + 1
        else:
            self.seen |= 1 << (self.accepted - 1 - f.seq)
        self.silent = 0
        self._advance(t_us)
        if t_us - t_k > self.certified_us:
            self.uncertified = min(self.uncertified + 1, 2**32 - 1)
            return int(Status.UNCERTIFIED)
        return int(Status.OK)

    def _fresh(self, k) -> bool:
        """The C's ``fresh``: command k never accepted (a window of 32 below the newest) and
        newer than every one accepted, or behind a buffer newer than the one in force."""
        if k >= self.accepted:
            return True
        if not self.buffer or k < self.applied_seq or self.accepted - 1 - k >= 32:
            return False
        return not (self.seen >> (self.accepted - 1 - k)) & 1

    def command(self, t_us: int):
        """(status, the command in force at ``t_us``); ``Status.SAFE``: the safe command."""
        if t_us < self.t_last:
            raise_time("node_command", t_us, self.t_last)
        self._advance(t_us)
        return (Status.SAFE if self.safe else Status.OK), self.u

    def due(self):
        """When the next buffered command is due [us], or None."""
        return self.pending[0][2] if self.pending else None

    def applied(self):
        """(sequence number, delay [us]) of the command in force, or None: u0 or the safe
        command."""
        return (self.applied_seq - 1, self.applied_delay_us) if self.applied_seq else None


def raise_time(what, t_us, t_last):
    """The ``TimeError`` of a time stamp before the node's last."""
    check(Status.E_TIME, what, {"t_us": t_us, "t_last": t_last}, {})


class Node:
    """The generated node C of a ``Library`` (the same methods as ``NodeTwin``).

    Parameters
    ----------
    library : Library
    design, u0, key, safe_after, unauthenticated
        As ``NodeTwin``.
    """

    def __init__(self, library, design, u0, key=None, safe_after=None, unauthenticated=False):
        card = NodeCard(library.card)
        d = card.design(design)
        self.card, self._fn = card, library.functions
        self._p = library.prefix
        self.handle = ctypes.create_string_buffer(int(self._fn["node_size"]()))
        key = _key(key, unauthenticated)
        safe_after = card.safe_after if safe_after is None else int(safe_after)
        if safe_after < 0:
            raise NcsgsValueError(f"safe_after must be >= 0 samples, got {safe_after!r}")
        self._key = key
        st = self._fn["node_init"](self.handle, d.index, key, u0, safe_after,
                                   UNAUTHENTICATED if unauthenticated else 0)
        check(st, f"{self._p}_node_init", {"u0": u0}, {})
        self._frame = ctypes.create_string_buffer(wire.SIZE)
        self._u = library.real_ctype()
        self._due = ctypes.c_uint64()
        self._counts = (ctypes.c_uint32 * len(REASONS))()

    def sample(self, t_us, y):
        """As ``NodeTwin.sample``."""
        st = self._fn["node_sample"](self.handle, t_us, y, self._frame)
        check(st, f"{self._p}_node_sample", {"y": y, "t_us": t_us}, {})
        return st, self._frame.raw

    def receive(self, data, t_us):
        """As ``NodeTwin.receive``."""
        st = self._fn["node_receive"](self.handle, data, len(data), t_us)
        if st == Status.E_TIME:
            check(st, f"{self._p}_node_receive", {"t_us": t_us}, {})
        return st

    def command(self, t_us):
        """As ``NodeTwin.command``."""
        st = self._fn["node_command"](self.handle, t_us, ctypes.byref(self._u))
        check(st, f"{self._p}_node_command", {"t_us": t_us}, {})
        return st, self._u.value

    def due(self):
        """As ``NodeTwin.due``."""
        return self._due.value if self._fn["node_due"](self.handle, ctypes.byref(self._due)) else None

    def applied(self):
        """As ``NodeTwin.applied``."""
        seq, delay = ctypes.c_uint32(), ctypes.c_uint32()
        if self._fn["node_applied"](self.handle, ctypes.byref(seq), ctypes.byref(delay)):
            return seq.value, delay.value
        return None

    @property
    def uncertified(self) -> int:
        """As ``NodeTwin.uncertified``."""
        count = ctypes.c_uint32()
        self._fn["node_uncertified"](self.handle, ctypes.byref(count))
        return count.value

    @property
    def rejected(self) -> dict:
        """As ``NodeTwin.rejected``."""
        self._fn["node_rejected"](self.handle, self._counts)
        return counts_by_reason(self._counts)


def frame_type(real):
    """The ctypes mirror of ``ncsgs_<p>_frame`` for the C type ``real`` of ``ncsgs_real``."""
    class CFrame(ctypes.Structure):
        _fields_ = [("kind", ctypes.c_uint8), ("flags", ctypes.c_uint16),
                    ("seq", ctypes.c_uint32), ("ack_seq", ctypes.c_uint32),
                    ("t_us", ctypes.c_uint64), ("ack_delay_us", ctypes.c_uint32),
                    ("value", real)]
    return CFrame


class Link:
    """The controller's end of the wire in the generated C of a ``Library``.

    ``receive(data)`` returns the sample (``wire.Frame``, newer than every one accepted) or
    raises ``FrameRejected``; ``command(sample, u)`` the frame answering it.

    Parameters
    ----------
    library : Library
    key : bytes, optional
        The 16-byte pre-shared key (required unless ``unauthenticated``).
    unauthenticated : bool
    """

    def __init__(self, library, key=None, unauthenticated=False):
        self._fn, self._p = library.functions, library.prefix
        self.handle = ctypes.create_string_buffer(int(self._fn["link_size"]()))
        key = _key(key, unauthenticated)
        st = self._fn["link_init"](self.handle, key, UNAUTHENTICATED if unauthenticated else 0)
        check(st, f"{self._p}_link_init", {}, {})
        self._build = NodeCard(library.card).build
        self._sample = frame_type(library.real_ctype)()
        self._frame = ctypes.create_string_buffer(wire.SIZE)
        self._counts = (ctypes.c_uint32 * len(REASONS))()

    def receive(self, data: bytes) -> wire.Frame:
        s = self._sample
        st = self._fn["link_receive"](self.handle, data, len(data), ctypes.byref(s))
        if st < 0:
            raise FrameRejected(st, f"{self._p}_link_receive: {Status(st).name}")
        return wire.Frame(s.kind, s.flags, self._build, s.seq, s.ack_seq, s.t_us,
                          s.ack_delay_us, s.value)

    def command(self, sample: wire.Frame, u: float) -> bytes:
        s = type(self._sample)(sample.kind, sample.flags, sample.seq, sample.ack_seq,
                               sample.t_us, sample.ack_delay_us, sample.value)
        st = self._fn["link_command"](self.handle, ctypes.byref(s), u, self._frame)
        check(st, f"{self._p}_link_command", {"u": u}, {})
        return self._frame.raw

    @property
    def rejected(self) -> dict:
        """As ``NodeTwin.rejected``."""
        self._fn["link_rejected"](self.handle, self._counts)
        return counts_by_reason(self._counts)
