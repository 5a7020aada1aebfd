"""MAVLink 2 (UDP, or any connection string: protocol.connection): dialect, signing, a counting parser, the endpoint.

Frame layout (MAVLink 2, all little-endian)::

    0xFD len incompat compat seq sysid compid msgid[3] | payload[len] | crc[2] | sig[13]?
    sig = link_id[1] timestamp[6] sha256(key + frame_without_last_6)[:6]

The CRC is X.25 over everything after 0xFD plus the message's CRC_EXTRA. The
signing timestamp counts 10 us since 2015-01-01 00:00 UTC (Unix 1420070400);
here it is derived from SIMULATION time, ``ts = epoch_offset + floor(t_sim / 10 us)``,
so replay protection behaves identically in lockstep, paced and real time.

The parser here does framing, CRC and signature checks itself, in a fixed
order (signature before the replay check, so a forged frame cannot advance a
stream's timestamp, which pymavlink's ``check_signature`` allows), and counts
each rejection by :class:`Reject`. Payload decoding is pymavlink's generated code.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import hmac
import math
import os
import secrets
import socket
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from protocol.codegen import ensure_generated

MAVLINK_EPOCH_UNIX_S = 1420070400
"""2015-01-01 00:00:00 UTC, origin of MAVLink signing timestamps [s since Unix epoch]."""
SIGNATURE_LEN = 13
HEADER_LEN = 10
STALE_WINDOW = 6_000_000
"""A new stream is refused if its timestamp is more than 60 s [10 us units] behind ours (as C/pymavlink)."""
LOCALHOST = "127.0.0.1"

_dialect: ModuleType | None = None


def dialect() -> ModuleType:
    """The generated Python dialect module (generated on first use in a fresh clone)."""
    global _dialect
    if _dialect is None:
        ensure_generated()
        from protocol.generated import tfr_mavlink

        _dialect = tfr_mavlink
    return _dialect


class Reject(enum.StrEnum):
    """Why an incoming frame (or byte run) was dropped. Every rejection is counted."""

    BAD_MAGIC = "bad_magic"  # bytes before a 0xFD start marker (one count per garbage run)
    MAVLINK1 = "mavlink1"  # 0xFE frame: MAVLink 1 is not accepted on this link
    TRUNCATED = "truncated"  # datagram ended inside a frame
    BAD_INCOMPAT = "bad_incompat"  # unknown incompat flag bit
    UNKNOWN_MSGID = "unknown_msgid"  # not in the dialect (CRC cannot be checked)
    BAD_LENGTH = "bad_length"  # payload longer than the message's largest payload
    BAD_CRC = "bad_crc"
    UNSIGNED = "unsigned"  # signing on and the message is not in accept_unsigned
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"  # timestamp not newer than the stream's last one
    STALE_STREAM = "stale_stream"  # new stream more than 60 s behind our timestamp
    DECODE_ERROR = "decode_error"  # pymavlink could not unpack the payload


# ---------------------------------------------------------------- signing / keys


class KeyFileError(ValueError):
    """A signing key file is missing, malformed, or readable by others."""


def sim_timestamp(t_sim: float, epoch_s: float = MAVLINK_EPOCH_UNIX_S) -> int:
    """Signing timestamp [10 us since 2015-01-01] for sim time ``t_sim`` [s].

    ``epoch_s`` is the Unix time [s] assigned to sim t = 0 (default: the
    MAVLink epoch itself, so the timestamp is just sim time in 10 us units).
    Use a per-run value (e.g. the wall time at run start, agreed by both ends)
    so frames recorded in an earlier run with the same key are refused as stale.
    """
    if not math.isfinite(t_sim) or t_sim < 0:
        raise ValueError(f"sim time must be finite and >= 0 s, got {t_sim!r}")
    return int(round((epoch_s - MAVLINK_EPOCH_UNIX_S) * 1e5)) + int(math.floor(t_sim * 1e5 + 1e-6))


def write_key_file(path: str | os.PathLike[str], key: bytes | None = None) -> bytes:
    """Write a 32-byte key as 64 hex characters, mode 0600; random key if ``key`` is None."""
    key = secrets.token_bytes(32) if key is None else key
    if len(key) != 32:
        raise KeyFileError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(key.hex() + "\n")
    os.chmod(p, 0o600)
    return key


def load_key_file(path: str | os.PathLike[str]) -> bytes:
    """Read a key written by :func:`write_key_file`; refuse group/world-readable files."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text().strip()
    except OSError as e:
        raise KeyFileError(f"cannot read signing key file {p}: {e}") from e
    if st.st_mode & 0o077:
        mode = f"{st.st_mode & 0o777:o}"
        raise KeyFileError(f"signing key file {p} is accessible by group/others (mode {mode}); chmod 600")
    try:
        key = bytes.fromhex(text)
    except ValueError as e:
        raise KeyFileError(f"signing key file {p} must hold 64 hex characters") from e
    if len(key) != 32:
        raise KeyFileError(f"signing key file {p} holds {len(key)} bytes, need 32")
    return key


PASSPHRASE_RULE = "printable ASCII without spaces, 1..64 characters (MAVProxy takes one word)"


def key_from_passphrase(passphrase: str) -> bytes:
    """32-byte key = SHA-256 of the ASCII passphrase, exactly as MAVProxy's ``signing key``
    (``hashlib.sha256(passphrase.encode('ascii'))``) and ArduPilot's tools derive it.

    Raises KeyFileError unless the passphrase is printable ASCII without whitespace
    (MAVProxy reads it as one command word and encodes it as ASCII).
    """
    if not (1 <= len(passphrase) <= 64 and all(33 <= ord(c) <= 126 for c in passphrase)):
        raise KeyFileError(f"signing passphrase must be {PASSPHRASE_RULE}")
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def load_passphrase_file(path: str | os.PathLike[str]) -> bytes:
    """Key from a file holding one passphrase line (mode 0600): sha256 of the passphrase."""
    p = Path(path)
    try:
        st = p.stat()
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise KeyFileError(f"cannot read signing passphrase file {p}: {e}") from e
    if st.st_mode & 0o077:
        raise KeyFileError(f"signing passphrase file {p} is accessible by group/others "
                           f"(mode {st.st_mode & 0o777:o}); chmod 600")
    lines = text.splitlines()
    if len(lines) != 1:
        raise KeyFileError(f"signing passphrase file {p} must hold exactly one line, got {len(lines)}")
    try:
        return key_from_passphrase(lines[0])
    except KeyFileError as e:
        raise KeyFileError(f"{p}: {e}") from None


def load_signing_key(key_file: str | os.PathLike[str] | None, passphrase_file: str | os.PathLike[str] | None
                     ) -> bytes:
    """The link key from exactly one of a key file (64 hex, the default) or a passphrase file."""
    if (key_file is None) == (passphrase_file is None):
        raise KeyFileError("give exactly one of --key FILE (64 hex characters) or --passphrase-file FILE")
    return load_key_file(key_file) if key_file is not None else load_passphrase_file(passphrase_file)


@dataclass
class SigningConfig:
    """Signing of one endpoint (both directions use the same key).

    key: 32-byte secret shared by both ends. link_id: 0..255, our outgoing
    link id. epoch_s: Unix time [s] of sim t = 0 (see :func:`sim_timestamp`).
    accept_unsigned: message ids accepted without signature (default none);
    TFR_SCHEDULE can never be accepted unsigned.
    """

    key: bytes
    link_id: int = 0
    epoch_s: float = MAVLINK_EPOCH_UNIX_S
    accept_unsigned: frozenset[int] = frozenset()

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise KeyFileError(f"signing key must have 32 bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {self.link_id}")
        if dialect().MAVLINK_MSG_ID_TFR_SCHEDULE in self.accept_unsigned:
            raise ValueError("TFR_SCHEDULE frames must be signed; remove it from accept_unsigned")

    @classmethod
    def from_key_file(cls, path: str | os.PathLike[str], **kw: Any) -> SigningConfig:
        return cls(key=load_key_file(path), **kw)


# ---------------------------------------------------------------- parser


@dataclass(frozen=True)
class Received:
    """A frame that passed every check. ``timestamp`` is the signing timestamp (None if unsigned)."""

    msg: Any
    frame: bytes
    signed: bool
    link_id: int | None
    timestamp: int | None


@dataclass(frozen=True)
class Rejected:
    """A dropped frame or byte run: reason, message id if the header was readable, detail."""

    reason: Reject
    msg_id: int | None
    detail: str
    frame: bytes = b""


@dataclass
class ParserCounters:
    """Per-endpoint receive statistics."""

    accepted: int = 0
    rejected: Counter[Reject] = field(default_factory=Counter)
    rejected_by_msg: Counter[tuple[Reject, str]] = field(default_factory=Counter)
    unsigned_accepted: int = 0

    def total_rejected(self) -> int:
        return sum(self.rejected.values())


class FrameParser:
    """Checks and decodes MAVLink 2 frames of the TFR dialect, one datagram at a time.

    Never raises on input bytes: every problem becomes a counted :class:`Rejected`.
    ``signing`` None accepts unsigned and signed frames without checking signatures.
    """

    def __init__(self, signing: SigningConfig | None = None) -> None:
        self.mod = dialect()
        self.signing = signing
        self.timestamp = 0
        """Our signing clock [10 us]: max of sim time and every accepted timestamp."""
        self.streams: dict[tuple[int, int, int], int] = {}
        self.counters = ParserCounters()
        self._decoder = self.mod.MAVLink(None)
        self._lengths = {mid: cls.unpacker.size for mid, cls in self.mod.mavlink_map.items()}

    def _name(self, msg_id: int | None) -> str:
        cls = self.mod.mavlink_map.get(msg_id) if msg_id is not None else None
        return cls.msgname if cls is not None else f"id{msg_id}"

    def _reject(self, out: list[Rejected], reason: Reject, msg_id: int | None, detail: str, frame: bytes = b"") -> None:
        self.counters.rejected[reason] += 1
        self.counters.rejected_by_msg[(reason, self._name(msg_id))] += 1
        out.append(Rejected(reason, msg_id, detail, frame))

    def parse(self, data: bytes) -> tuple[list[Received], list[Rejected]]:
        """Split ``data`` (one datagram) into frames; return (accepted, rejected)."""
        good: list[Received] = []
        bad: list[Rejected] = []
        i, n = 0, len(data)
        while i < n:
            if data[i] != 0xFD:
                j = i
                while j < n and data[j] not in (0xFD, 0xFE):
                    j += 1
                if j > i:
                    self._reject(bad, Reject.BAD_MAGIC, None, f"{j - i} bytes without a start marker")
                if j < n and data[j] == 0xFE:
                    self._reject(bad, Reject.MAVLINK1, None, "MAVLink 1 frame")
                    j += 1
                i = j
                continue
            if n - i < HEADER_LEN:
                self._reject(bad, Reject.TRUNCATED, None, f"{n - i} bytes, header needs {HEADER_LEN}")
                break
            plen, incompat = data[i + 1], data[i + 2]
            msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            flen = HEADER_LEN + plen + 2 + (SIGNATURE_LEN if incompat & 1 else 0)
            if n - i < flen:
                self._reject(bad, Reject.TRUNCATED, msg_id, f"{n - i} of {flen} bytes", bytes(data[i:]))
                break
            frame = bytes(data[i : i + flen])
            i += flen
            rec = self._check(frame, plen, incompat, msg_id, bad)
            if rec is not None:
                good.append(rec)
        return good, bad

    def _check(self, frame: bytes, plen: int, incompat: int, msg_id: int, bad: list[Rejected]) -> Received | None:
        if incompat & ~1:
            self._reject(bad, Reject.BAD_INCOMPAT, msg_id, f"incompat flags 0x{incompat:02x}", frame)
            return None
        cls = self.mod.mavlink_map.get(msg_id)
        if cls is None:
            self._reject(bad, Reject.UNKNOWN_MSGID, msg_id, f"message id {msg_id} not in the dialect", frame)
            return None
        if plen > self._lengths[msg_id]:
            self._reject(bad, Reject.BAD_LENGTH, msg_id, f"payload {plen} > {self._lengths[msg_id]} bytes", frame)
            return None
        crc = self.mod.x25crc(frame[1 : HEADER_LEN + plen])
        crc.accumulate(bytes([cls.crc_extra]))
        if crc.crc != struct.unpack_from("<H", frame, HEADER_LEN + plen)[0]:
            self._reject(bad, Reject.BAD_CRC, msg_id, "checksum mismatch", frame)
            return None
        signed = bool(incompat & 1)
        link_id = ts = None
        if signed:
            link_id = frame[-13]
            ts = int.from_bytes(frame[-12:-6], "little")
        if self.signing is not None:
            if not signed:
                if msg_id not in self.signing.accept_unsigned:
                    self._reject(bad, Reject.UNSIGNED, msg_id, "unsigned frame", frame)
                    return None
                self.counters.unsigned_accepted += 1
            else:
                sig = hashlib.sha256(self.signing.key + frame[:-6]).digest()[:6]
                if not hmac.compare_digest(sig, frame[-6:]):
                    self._reject(bad, Reject.BAD_SIGNATURE, msg_id, "signature does not verify", frame)
                    return None
                stream = (link_id, frame[5], frame[6])
                last = self.streams.get(stream)
                if last is not None and ts <= last:
                    self._reject(bad, Reject.REPLAY, msg_id, f"timestamp {ts} <= last {last} of stream {stream}", frame)
                    return None
                if last is None and ts + STALE_WINDOW < self.timestamp:
                    why = f"new stream {ts} older than {self.timestamp}"
                    self._reject(bad, Reject.STALE_STREAM, msg_id, why, frame)
                    return None
                self.streams[stream] = ts
                self.timestamp = max(self.timestamp, ts)
        try:
            msg = self._decoder.decode(bytearray(frame))
        except Exception as e:  # pymavlink raises MAVError, struct.error, TypeError...
            self._reject(bad, Reject.DECODE_ERROR, msg_id, str(e), frame)
            return None
        self.counters.accepted += 1
        return Received(msg, frame, signed, link_id, ts)


# ---------------------------------------------------------------- encoder / endpoint


class FrameEncoder:
    """Packs dialect messages into MAVLink 2 frames, signed with sim-time timestamps."""

    def __init__(self, sysid: int, compid: int, signing: SigningConfig | None, parser: FrameParser | None = None):
        self.mod = dialect()
        self._mav = self.mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing = signing
        self.parser = parser  # shares the signing clock (timestamps stay above received ones)
        if signing is not None:
            self._mav.signing.secret_key = signing.key
            self._mav.signing.link_id = signing.link_id
            self._mav.signing.sign_outgoing = True

    def encode(self, msg: Any, t_sim: float) -> bytes:
        """Frame for ``msg`` at sim time ``t_sim`` [s]; timestamp = max(sim time, last + 1)."""
        if self.signing is not None:
            ts = sim_timestamp(t_sim, self.signing.epoch_s)
            floor = self.parser.timestamp if self.parser is not None else 0
            self._mav.signing.timestamp = max(ts, self._mav.signing.timestamp, floor)
        frame = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        if self.signing is not None and self.parser is not None:
            self.parser.timestamp = max(self.parser.timestamp, self._mav.signing.timestamp - 1)
        return frame


class MavlinkEndpoint:
    """A MAVLink 2 endpoint: UDP on 127.0.0.1 by default, or any connection string.

    Parameters
    ----------
    sysid, compid : our MAVLink system / component id (1..255).
    signing : SigningConfig, or None for an unsigned link (tests, debugging only).
    port : local UDP port, 0 = pick a free one (see ``address``).
    peer : (host, port) to send to; if None, replies go to the sender of the last accepted frame.
    tlog : optional :class:`protocol.logs.TlogWriter`; every frame sent, and every
        received frame with a valid CRC, is appended (sim-time stamped).
    conn : a connection string (``protocol.connection``: udpin:, udpout:, tcpin:, tcp:,
        serial:); when given, ``port`` and ``peer`` are not used.
    """

    def __init__(self, sysid: int, compid: int, signing: SigningConfig | None, port: int = 0,
                 peer: tuple[str, int] | None = None, tlog: Any = None, conn: str | None = None) -> None:
        from protocol.connection import ConnSpec, UdpTransport, open_transport

        self.mod = dialect()
        self.parser = FrameParser(signing)
        self.encoder = FrameEncoder(sysid, compid, signing, self.parser)
        self._ids, self._signing = (sysid, compid), signing
        self._streams: dict[int, FrameEncoder] = {}
        if conn is not None:
            self.transport = open_transport(conn)
        else:
            spec = ConnSpec("udpin", LOCALHOST, port)
            self.transport = UdpTransport(spec, bind=(LOCALHOST, port), peer=peer)
            self.transport.learn_peer = False  # a learned peer is set from accepted frames below
        self.tlog = tlog
        self.t_sim = 0.0

    @property
    def sock(self) -> socket.socket:
        """The UDP socket (UDP transports only)."""
        return self.transport.sock

    @property
    def peer(self) -> tuple[str, int] | None:
        return getattr(self.transport, "peer", None)

    @peer.setter
    def peer(self, addr: tuple[str, int] | None) -> None:
        self.transport.peer = addr

    @property
    def sent(self) -> int:
        return self.transport.sent

    @property
    def send_errors(self) -> int:
        return self.transport.send_errors

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.address

    @property
    def counters(self) -> ParserCounters:
        return self.parser.counters

    def send(self, msg: Any, t_sim: float, stream: int = 0) -> bytes:
        """Encode, sign and send ``msg`` at sim time ``t_sim`` [s] to the peer; return the frame.

        ``stream`` n > 0 signs on a second signing stream, link id = ours + n, with its own
        timestamps (MAVLink 2 checks replay per (link id, system, component)). Its timestamp is
        max(sim time, its last + 1), not pushed up by the main stream: a frame stamped ahead on
        the main stream (a schedule carrying a modelled solve time) does not delay it.
        """
        if not self.transport.stream and self.peer is None and not getattr(self.transport, "learn_peer", False):
            raise RuntimeError("no peer address yet: pass peer= or receive a frame first")
        self.t_sim = t_sim
        frame = self._encoder(stream).encode(msg, t_sim)
        self.transport.send(frame)  # dropped and counted if it cannot go now, like a radio; never blocks
        if self.tlog is not None:
            self.tlog.write(frame, t_sim)
        return frame

    def _encoder(self, stream: int) -> FrameEncoder:
        if stream == 0:
            return self.encoder
        if stream not in self._streams:
            if self._signing is None:
                self._streams[stream] = FrameEncoder(*self._ids, None)
            else:
                link_id = (self._signing.link_id + stream) % 256
                self._streams[stream] = FrameEncoder(*self._ids, dataclasses.replace(self._signing, link_id=link_id))
        return self._streams[stream]

    def poll(self, t_sim: float | None = None, max_datagrams: int = 1000) -> list[Received]:
        """Read every pending datagram without blocking; return the accepted frames.

        ``t_sim`` [s] stamps the tlog entries of received frames (default: last send time).
        """
        return self.poll_all(t_sim, max_datagrams)[0]

    def poll_all(self, t_sim: float | None = None, max_datagrams: int = 1000) -> tuple[list[Received], list]:
        """Like ``poll``, but also return the rejected frames (with their ``reason``), so a
        receiver can nack what it refused (e.g. an unsigned schedule). Counters are updated
        either way; well-formed but refused frames are kept in the tlog as evidence."""
        t = self.t_sim if t_sim is None else t_sim
        good_all: list[Received] = []
        bad_all: list = []
        for data, addr in self.transport.recv()[:max_datagrams]:
            good, bad = self.parser.parse(data)
            if good and addr is not None and self.peer is None:
                self.peer = addr
            if self.tlog is not None:
                for r in good:
                    self.tlog.write(r.frame, t)
                for r in bad:
                    if r.reason in (Reject.UNSIGNED, Reject.BAD_SIGNATURE, Reject.REPLAY, Reject.STALE_STREAM):
                        self.tlog.write(r.frame, t)
            good_all.extend(good)
            bad_all.extend(bad)
        return good_all, bad_all

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> MavlinkEndpoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
