"""MAVLink endpoints by connection string, as MAVProxy and pymavlink users write them.

Grammar (one string per endpoint)::

    udpin:HOST:PORT     listen on HOST:PORT (UDP); replies go to the last sender   (alias udp:)
    udpout:HOST:PORT    send to HOST:PORT (UDP) from an ephemeral port; replies are read there
    tcpin:HOST:PORT     listen on HOST:PORT (TCP), one client at a time (a new one replaces it)
    tcp:HOST:PORT       connect to HOST:PORT (TCP), reconnecting every second while refused
    serial:DEVICE:BAUD  a serial device (raw 8N1, no flow control), e.g. serial:/dev/ttyUSB0:57600

HOST is an IPv4 address or ``localhost``; PORT 1..65535 (0 = any free port for udpin/tcpin).
BAUD is a standard rate (:data:`BAUDS`). Nothing here ever blocks: a send that the socket or
device cannot take now is dropped and counted, as a radio would drop it.

Datagram transports (UDP) carry one or more whole frames per datagram. Stream transports (TCP,
serial) carry a byte stream; :class:`StreamFramer` cuts it into MAVLink 2 frames by their length
byte (10 header + len + 2 CRC [+ 13 signature] bytes), passing bytes outside a frame on as they
are, so the frame parser counts them (``bad_magic``) and checks every CRC and signature itself.
"""

from __future__ import annotations

import errno
import os
import socket
import termios
import time
import tty
from dataclasses import dataclass

KINDS = ("udpin", "udpout", "tcpin", "tcp", "serial")
ALIASES = {"udp": "udpin"}
BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
"""Serial rates accepted [bit/s] (termios B* constants on Linux)."""
GRAMMAR = "udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT or serial:DEVICE:BAUD"
MAX_OUT_BYTES = 65536
"""Bound of a stream transport's outgoing buffer [bytes]; a frame that does not fit is dropped."""


class BadConnection(ValueError):
    """A connection string that does not parse, or an endpoint that cannot be opened."""


@dataclass(frozen=True)
class ConnSpec:
    """A parsed connection string. kind in KINDS; host/port for UDP/TCP; device/baud for serial."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def stream(self) -> bool:
        """True for byte streams (TCP, serial), False for datagrams (UDP)."""
        return self.kind in ("tcpin", "tcp", "serial")

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def _bad(text: str, why: str) -> BadConnection:
    return BadConnection(f"bad connection string {text!r}: {why}; allowed: {GRAMMAR}")


def parse_connection(text: str) -> ConnSpec:
    """Parse a connection string (module docstring); BadConnection names what is wrong."""
    if not isinstance(text, str) or ":" not in text:
        raise _bad(str(text), "expected KIND:...")
    kind, rest = text.split(":", 1)
    kind = ALIASES.get(kind.lower(), kind.lower())
    if kind not in KINDS:
        raise _bad(text, f"unknown kind {kind!r}")
    if kind == "serial":
        dev, sep, baud = rest.rpartition(":")
        if not sep or not dev:
            raise _bad(text, "serial needs DEVICE:BAUD")
        if not baud.isdigit() or int(baud) not in BAUDS:
            raise _bad(text, f"baud {baud!r} is not one of {', '.join(map(str, BAUDS))}")
        return ConnSpec("serial", device=dev, baud=int(baud))
    host, sep, port = rest.rpartition(":")
    if not sep or not host:
        raise _bad(text, f"{kind} needs HOST:PORT")
    if host.lower() == "localhost":
        host = "127.0.0.1"
    try:
        socket.inet_aton(host)
        if host.count(".") != 3:
            raise OSError
    except OSError:
        raise _bad(text, f"host {host!r} is not an IPv4 address") from None
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise _bad(text, f"port {port!r} is not in 0..65535")
    if int(port) == 0 and kind in ("udpout", "tcp"):
        raise _bad(text, f"{kind} needs the peer's port (1..65535)")
    return ConnSpec(kind, host=host, port=int(port))


# ---------------------------------------------------------------- stream framing


class StreamFramer:
    """Cuts a MAVLink byte stream into frames (and runs of bytes outside frames).

    A frame starts at 0xFD (MAVLink 2) with length 12 + payload_len + 13 * signed; a 0xFE
    (MAVLink 1) start is handed on as one byte for the parser to refuse. A chunk that is not a
    whole frame is only ever bytes between frames.
    """

    MAX_GARBAGE = 512
    """Bytes outside frames held back at most [bytes] (then handed on as one run)."""

    def __init__(self) -> None:
        self.buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        self.buf += data
        out: list[bytes] = []
        while self.buf:
            i = self.buf.find(0xFD)
            if i < 0 and len(self.buf) <= self.MAX_GARBAGE:
                break  # a run of bytes outside frames is handed on whole, when the next frame starts
            if i != 0:
                j = len(self.buf) if i < 0 else i
                out.append(bytes(self.buf[:j]))
                del self.buf[:j]
                continue
            if len(self.buf) < 3:
                break
            n = 12 + self.buf[1] + (13 if self.buf[2] & 1 else 0)
            if len(self.buf) < n:
                break
            out.append(bytes(self.buf[:n]))
            del self.buf[:n]
        return out


# ---------------------------------------------------------------- transports


class Transport:
    """Common counters; subclasses implement send / recv / close (all non-blocking)."""

    stream = False

    def __init__(self, spec: ConnSpec) -> None:
        self.spec = spec
        self.sent = 0
        self.send_errors = 0
        self.bytes_sent = 0
        self.bytes_received = 0

    def fileno(self) -> int:
        raise NotImplementedError

    def send(self, data: bytes) -> bool:
        raise NotImplementedError

    def recv(self) -> list[tuple[bytes, object]]:
        """Everything readable now: (chunk, source address or None)."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def stats(self) -> dict:
        return {"connection": str(self.spec), "sent": self.sent, "send_errors": self.send_errors,
                "bytes_sent": self.bytes_sent, "bytes_received": self.bytes_received}


class UdpTransport(Transport):
    """udpin (bind HOST:PORT, learn the peer) or udpout (ephemeral port, fixed peer)."""

    def __init__(self, spec: ConnSpec, bind: tuple[str, int] | None = None,
                 peer: tuple[str, int] | None = None) -> None:
        super().__init__(spec)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if bind is None:
            bind = (spec.host, spec.port) if spec.kind == "udpin" else (
                "127.0.0.1" if spec.host.startswith("127.") else "0.0.0.0", 0)
        try:
            self.sock.bind(bind)
        except OSError as e:
            self.sock.close()
            raise BadConnection(f"{spec}: cannot bind UDP {bind[0]}:{bind[1]}: {e.strerror}") from None
        self.sock.setblocking(False)
        self.peer = peer if peer is not None else ((spec.host, spec.port) if spec.kind == "udpout" else None)
        self.learn_peer = spec.kind == "udpin" and peer is None

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> bool:
        if self.peer is None:
            self.send_errors += 1  # nobody has spoken to us yet: nowhere to send
            return False
        try:
            self.sock.sendto(data, self.peer)
        except (BlockingIOError, ConnectionRefusedError, OSError):
            self.send_errors += 1
            return False
        self.sent += 1
        self.bytes_sent += len(data)
        return True

    def recv(self) -> list[tuple[bytes, object]]:
        out = []
        for _ in range(1000):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, ConnectionRefusedError):
                break
            self.bytes_received += len(data)
            if self.learn_peer:
                self.peer = addr
            out.append((data, addr))
        return out

    def close(self) -> None:
        self.sock.close()


class _StreamTransport(Transport):
    """Shared buffering of TCP and serial: bounded outgoing buffer, framer on input."""

    stream = True

    def __init__(self, spec: ConnSpec) -> None:
        super().__init__(spec)
        self.framer = StreamFramer()
        self._out = bytearray()

    def _write(self, data: bytes) -> int:
        raise NotImplementedError

    def _read(self) -> bytes | None:
        """Bytes available now (b"" if none), None if the other end went away."""
        raise NotImplementedError

    def _connected(self) -> bool:
        return True

    def flush(self) -> None:
        while self._out and self._connected():
            try:
                n = self._write(bytes(self._out))
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._lost()
                return
            if n <= 0:
                return
            del self._out[:n]

    def _lost(self) -> None:
        self._out.clear()

    def send(self, data: bytes) -> bool:
        if not self._connected() or len(self._out) + len(data) > MAX_OUT_BYTES:
            self.send_errors += 1
            return False
        self._out += data
        self.sent += 1
        self.bytes_sent += len(data)
        self.flush()
        return True

    def recv(self) -> list[tuple[bytes, object]]:
        self.flush()
        out: list[tuple[bytes, object]] = []
        for _ in range(64):
            data = self._read()
            if not data:
                break
            self.bytes_received += len(data)
            out += [(c, None) for c in self.framer.feed(data)]
        return out


class SerialTransport(_StreamTransport):
    """A serial device (or pty) in raw 8N1 at ``baud``, non-blocking."""

    def __init__(self, spec: ConnSpec) -> None:
        super().__init__(spec)
        try:
            self.fd = os.open(spec.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as e:
            raise BadConnection(f"{spec}: cannot open serial device {spec.device}: {e.strerror}") from None
        try:
            tty.setraw(self.fd)
            attr = termios.tcgetattr(self.fd)
            speed = getattr(termios, f"B{spec.baud}")
            attr[4] = attr[5] = speed  # ispeed, ospeed
            attr[2] &= ~(termios.CRTSCTS | termios.PARENB | termios.CSTOPB)
            attr[2] |= termios.CLOCAL | termios.CREAD | termios.CS8
            termios.tcsetattr(self.fd, termios.TCSANOW, attr)
        except termios.error as e:
            os.close(self.fd)
            raise BadConnection(f"{spec}: {spec.device} is not a serial device: {e.args[-1]}") from None

    def fileno(self) -> int:
        return self.fd

    def _write(self, data: bytes) -> int:
        return os.write(self.fd, data)

    def _read(self) -> bytes | None:
        try:
            return os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as e:
            if e.errno == errno.EIO:  # pty whose other side is closed: nothing to read
                return b""
            raise

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


class TcpTransport(_StreamTransport):
    """tcpin (listen, accept one client) or tcp (connect, retry every ``retry_s``)."""

    def __init__(self, spec: ConnSpec, retry_s: float = 1.0) -> None:
        super().__init__(spec)
        self.retry_s = retry_s
        self.listener: socket.socket | None = None
        self.sock: socket.socket | None = None
        self._next_try = 0.0
        self.connects = 0
        if spec.kind == "tcpin":
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self.listener.bind((spec.host, spec.port))
            except OSError as e:
                self.listener.close()
                raise BadConnection(f"{spec}: cannot listen on TCP {spec.host}:{spec.port}: {e.strerror}") from None
            self.listener.listen(1)
            self.listener.setblocking(False)
        else:
            self._connected()

    @property
    def address(self) -> tuple[str, int]:
        return (self.listener or self.sock).getsockname()

    def fileno(self) -> int:
        s = self.sock or self.listener
        return s.fileno() if s is not None else -1

    def _connected(self) -> bool:
        if self.listener is not None:
            try:
                s, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                s = None
            if s is not None:
                if self.sock is not None:
                    self.sock.close()
                s.setblocking(False)
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self.sock, self.framer = s, StreamFramer()
                self.connects += 1
            return self.sock is not None
        if self.sock is None and time.monotonic() >= self._next_try:
            self._next_try = time.monotonic() + self.retry_s
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.settimeout(0.2)
            try:
                s.connect((self.spec.host, self.spec.port))
            except OSError:
                s.close()
                return False
            s.setblocking(False)
            self.sock, self.framer = s, StreamFramer()
            self.connects += 1
        return self.sock is not None

    def _write(self, data: bytes) -> int:
        return self.sock.send(data)

    def _read(self) -> bytes | None:
        if not self._connected():
            return b""
        try:
            data = self.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            data = b""
        if not data:  # peer closed: drop the socket, accept / reconnect later
            self._lost()
            return b""
        return data

    def _lost(self) -> None:
        super()._lost()
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def close(self) -> None:
        for s in (self.sock, self.listener):
            if s is not None:
                s.close()
        self.sock = self.listener = None


def open_transport(conn: str | ConnSpec) -> Transport:
    """Open the endpoint of a connection string (BadConnection if it fails)."""
    spec = parse_connection(conn) if isinstance(conn, str) else conn
    if spec.kind in ("udpin", "udpout"):
        return UdpTransport(spec)
    if spec.kind == "serial":
        return SerialTransport(spec)
    return TcpTransport(spec)
