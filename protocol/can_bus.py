"""CAN between plant and firmware: the DBC codec, a LAWICEL (slcan) adapter on a pseudo-terminal, the client bus.

Wire: classic CAN frames carried as LAWICEL ASCII lines over a pty, as USB-CAN
adapters do. The plant owns the pty (:class:`SlcanPtyServer`, master side) and
the firmware / emulated satellite opens ``server.path`` with python-can's
``slcan`` interface (:func:`open_client_bus`) or, in C, as a serial port.

LAWICEL lines handled by the server (each ends in ``\\r``; reply ``\\r`` ok, ``\\a`` error)::

    S0..S8 / s<btr>  set bitrate       O / L  open (normal / listen-only)    C  close
    tIIILDD..        11-bit frame      TIIIIIIIILDD..  29-bit frame  (reply z\\r / Z\\r)
    rIIIL / RIIIIIIIIL remote frames   V / v / N  version, serial     F  status flags   Zn timestamps

Neither side can deadlock on a full pty buffer: the server writes non-blocking
from its own thread with a bounded outgoing buffer (frames beyond it are dropped
and counted), and the client side reads with a ``can.Notifier`` thread.

On a bus the plant is one node among others: :func:`open_plant_can` gives it either its
own adapter (``pty``, the server above) or a :class:`CanNode` on any python-can interface
(``slcan`` on a USB adapter or a ``tfr-hil canbus`` pty, ``socketcan``, ``virtual``),
with the same ``send`` / ``recv`` / ``set_time`` / ``counters`` / ``close`` API.
"""

from __future__ import annotations

import os
import queue
import select
import threading
import tty
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import can
import cantools

DBC_PATH = Path(__file__).resolve().parent / "tfr.dbc"


class CanDecodeError(ValueError):
    """A frame that is not in the database or does not decode (wrong length, bad id)."""


class CanCodec:
    """Encode / decode TFR CAN frames by message name, physical units (cantools, tfr.dbc)."""

    def __init__(self, dbc_path: str | os.PathLike[str] = DBC_PATH) -> None:
        self.db = cantools.database.load_file(str(dbc_path))
        self.rejected: Counter[str] = Counter()

    def encode(self, name: str, signals: dict[str, float], t_sim: float = 0.0, clip: bool = True) -> can.Message:
        """Frame for message ``name``; values in physical units; ``clip`` saturates to the DBC range.

        Raises KeyError for an unknown name and ValueError for a missing signal.
        """
        m = self.db.get_message_by_name(name)
        vals = dict(signals)
        missing = {s.name for s in m.signals} - vals.keys()
        if missing:
            raise ValueError(f"{name}: missing signals {sorted(missing)}")
        if clip:
            for s in m.signals:
                lo, hi = s.minimum, s.maximum
                if lo is not None and hi is not None:
                    vals[s.name] = min(max(vals[s.name], lo), hi)
        data = m.encode(vals, strict=not clip)
        return can.Message(timestamp=t_sim, arbitration_id=m.frame_id, is_extended_id=False, data=data)

    def decode(self, msg: can.Message) -> tuple[str, dict[str, float]]:
        """(message name, signals in physical units); raises CanDecodeError and counts the reason."""
        if msg.is_extended_id or msg.is_remote_frame:
            self.rejected["not_data_11bit"] += 1
            raise CanDecodeError(f"0x{msg.arbitration_id:x}: extended or remote frame is not in tfr.dbc")
        try:
            m = self.db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            self.rejected["unknown_id"] += 1
            raise CanDecodeError(f"unknown CAN id 0x{msg.arbitration_id:x}") from None
        if len(msg.data) != m.length:
            self.rejected["bad_length"] += 1
            raise CanDecodeError(f"{m.name}: {len(msg.data)} data bytes, expected {m.length}")
        try:
            return m.name, m.decode(bytes(msg.data), decode_choices=False)
        except Exception as e:  # noqa: BLE001 - cantools raises several types on bad payloads
            self.rejected["undecodable"] += 1
            raise CanDecodeError(f"{m.name}: {e}") from None

    # -- thruster commands: 12 on-times in THR_CMD_1..3, 4 per frame, each frame tagged with k mod 2^16

    def encode_thruster_command(self, k: int, on_time_s: Iterable[float], t_sim: float = 0.0) -> list[can.Message]:
        """THR_CMD frames for period k; on_time_s [s] per thruster (6 or 12), clipped to 0..409.5 ms."""
        on = list(on_time_s)
        if len(on) not in (6, 12):
            raise ValueError(f"need 6 or 12 on-times, got {len(on)}")
        on += [0.0] * (-len(on) % 4)
        return [self.encode(f"THR_CMD_{f + 1}", {"k16": k & 0xFFFF, **{f"on_{4 * f + i + 1}": on[4 * f + i] * 1e3
                                                                         for i in range(4)}}, t_sim)
                for f in range(len(on) // 4)]


def _lawicel_frame(msg: can.Message) -> bytes:
    data = bytes(msg.data)
    if msg.is_extended_id:
        head = ("R" if msg.is_remote_frame else "T") + f"{msg.arbitration_id:08X}"
    else:
        head = ("r" if msg.is_remote_frame else "t") + f"{msg.arbitration_id:03X}"
    body = "" if msg.is_remote_frame else data.hex().upper()
    return f"{head}{msg.dlc if msg.is_remote_frame else len(data)}{body}\r".encode()


def _parse_frame(line: str) -> can.Message:
    """LAWICEL t/T/r/R line (no terminator) -> Message; ValueError if malformed."""
    ext = line[0] in "TR"
    n_id = 8 if ext else 3
    can_id = int(line[1 : 1 + n_id], 16)
    dlc = int(line[1 + n_id])
    if dlc > 8 or can_id >= (1 << (29 if ext else 11)):
        raise ValueError("dlc or id out of range")
    remote = line[0] in "rR"
    hexdata = line[2 + n_id :]
    if remote:
        if hexdata:
            raise ValueError("remote frame with data")
        data = b""
    else:
        if len(hexdata) != 2 * dlc:
            raise ValueError("data length does not match dlc")
        data = bytes.fromhex(hexdata)
    return can.Message(arbitration_id=can_id, is_extended_id=ext, is_remote_frame=remote, dlc=dlc, data=data)


class SlcanPtyServer:
    """Plant-side LAWICEL adapter on a pseudo-terminal; the peer opens :attr:`path`.

    Parameters
    ----------
    listeners : callables receiving each can.Message from the peer (timestamp = sim time [s]).
        Frames are also queued for :meth:`recv` unless ``queue_frames`` is False.
    log : optional :class:`protocol.logs.CanLogWriter`; frames both ways are logged.
    max_out_bytes : bound of the outgoing buffer; a frame that does not fit is dropped and counted.
    """

    def __init__(self, listeners: Iterable[Callable[[can.Message], Any]] = (), log: Any = None,
                 queue_frames: bool = True, max_out_bytes: int = 65536) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # keep the slave open: the master never sees EIO when the peer closes
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.listeners = list(listeners)
        self.log = log
        self.queue: queue.SimpleQueue[can.Message] | None = queue.SimpleQueue() if queue_frames else None
        self.max_out_bytes = max_out_bytes
        self.t_sim = 0.0
        self.is_open = False
        self.bitrate_cmd = ""
        self.counters: Counter[str] = Counter()
        self._out = bytearray()
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="slcan-pty", daemon=True)
        self._thread.start()

    def set_time(self, t_sim: float) -> None:
        """Current sim time [s], used to stamp received frames and log entries."""
        self.t_sim = t_sim
        if self.log is not None:
            self.log.set_time(t_sim)

    def send(self, msg: can.Message) -> bool:
        """Queue a frame to the peer (never blocks); False if dropped (buffer full or channel closed)."""
        line = _lawicel_frame(msg)
        with self._lock:
            if not self.is_open:
                self.counters["tx_dropped_closed"] += 1
                return False
            if len(self._out) + len(line) > self.max_out_bytes:
                self.counters["tx_dropped_full"] += 1
                return False
            self._out += line
            self.counters["tx"] += 1
        if self.log is not None:
            self.log.write(msg, self.t_sim)
        self._wake()
        return True

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Next frame from the peer, or None after ``timeout`` [s] (wall clock)."""
        if self.queue is None:
            raise RuntimeError("queue_frames=False: use listeners")
        try:
            return self.queue.get(timeout=timeout) if timeout else self.queue.get_nowait()
        except queue.Empty:
            return None

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except BlockingIOError:
            pass

    def _reply(self, data: bytes) -> None:
        with self._lock:
            self._out += data

    def _handle_line(self, line: str) -> None:
        if not line:
            return
        c = line[0]
        if c in "tTrR":
            if not self.is_open:
                self.counters["rx_while_closed"] += 1
                self._reply(b"\a")
                return
            try:
                msg = _parse_frame(line)
            except (ValueError, IndexError):
                self.counters["rx_malformed"] += 1
                self._reply(b"\a")
                return
            msg.timestamp = self.t_sim
            msg.is_rx = True
            self.counters["rx"] += 1
            self._reply(b"z\r" if c in "tr" else b"Z\r")
            if self.log is not None:
                self.log.write(msg, self.t_sim)
            if self.queue is not None:
                self.queue.put(msg)
            for cb in self.listeners:
                cb(msg)
        elif c in "Ss":
            self.bitrate_cmd = line
            self._reply(b"\r")
        elif c in "OL":
            self.is_open = True
            self._reply(b"\r")
        elif c == "C":
            self.is_open = False
            self._reply(b"\r")
        elif c in "Vv":
            self._reply(b"V1013\r" if c == "V" else b"v1013\r")
        elif c == "N":
            self._reply(b"NTFR1\r")
        elif c == "F":
            self._reply(b"F00\r")
        elif c in "ZXWMm":
            self._reply(b"\r")
        else:
            self.counters["rx_unknown_cmd"] += 1
            self._reply(b"\a")

    def _run(self) -> None:
        buf = bytearray()
        while not self._stop:
            with self._lock:
                want_write = bool(self._out)
            try:
                r, w, _ = select.select([self.master, self._wake_r], [self.master] if want_write else [], [], 0.2)
            except (OSError, ValueError):
                break
            if self._wake_r in r:
                os.read(self._wake_r, 4096)
            if self.master in r:
                try:
                    chunk = os.read(self.master, 65536)
                except (BlockingIOError, InterruptedError):
                    chunk = b""
                except OSError:
                    break
                buf += chunk
                while True:
                    i = buf.find(b"\r")
                    if i < 0:
                        if len(buf) > 64:  # no LAWICEL line is this long: resynchronise
                            self.counters["rx_overlong"] += 1
                            buf.clear()
                        break
                    line = bytes(buf[:i]).decode("ascii", "replace").lstrip("\n")
                    del buf[: i + 1]
                    self._handle_line(line)
            if w:
                with self._lock:
                    try:
                        n = os.write(self.master, self._out)
                        del self._out[:n]
                    except (BlockingIOError, InterruptedError):
                        pass
                    except OSError:
                        self._out.clear()

    def close(self) -> None:
        self._stop = True
        self._wake()
        self._thread.join(timeout=2.0)
        for fd in (self.master, self._slave, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> SlcanPtyServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_client_bus(path: str, bitrate: int = 500_000) -> can.BusABC:
    """Open the firmware / emulated-satellite end of the pty (python-can slcan, no 2 s open delay)."""
    return can.Bus(interface="slcan", channel=path, bitrate=bitrate, sleep_after_open=0)


def open_bus(interface: str, channel: str | None, bitrate: int = 500_000, listen_only: bool = False) -> can.BusABC:
    """Open any python-can interface as a node: ``slcan`` (a USB-CAN adapter or a ``tfr-hil canbus``
    pty; no 2 s open delay), ``socketcan`` (Linux, e.g. can0), ``virtual`` (in-process only), ...

    Raises ValueError (one line: what failed, what is allowed) instead of python-can's exceptions.
    """
    if interface not in can.VALID_INTERFACES:
        raise ValueError(f"unknown CAN interface {interface!r}; python-can knows: "
                         f"{', '.join(sorted(can.VALID_INTERFACES))}")
    if not 10_000 <= bitrate <= 1_000_000:
        raise ValueError(f"CAN bitrate must be 10000..1000000 bit/s, got {bitrate}")
    kw: dict[str, Any] = {"bitrate": bitrate}
    if interface == "slcan":
        if not channel:
            raise ValueError("--can-interface slcan needs --can-channel (the adapter's serial device or pty)")
        kw.update(sleep_after_open=0, listen_only=listen_only)
    try:
        return can.Bus(interface=interface, channel=channel, **kw)
    except (can.CanError, OSError, ValueError, ImportError) as e:
        raise ValueError(f"cannot open CAN interface {interface} channel {channel}: {e}") from None


class CanNode:
    """One node on a bus through any python-can interface, with a ``can.Notifier`` reader thread
    and non-blocking sends (the same API as :class:`SlcanPtyServer`: ``path``, ``is_open``, ``send``,
    ``recv``, ``set_time``, ``counters``, ``close``).

    Received frames go to ``listeners`` and a queue (:meth:`recv`); python-can stamps
    them with wall time, so they are re-stamped with :attr:`t_sim` [s] (sim time).
    """

    is_open = True  # an opened python-can bus is on the bus

    def __init__(self, interface: str, channel: str | None, bitrate: int = 500_000,
                 listeners: Iterable[Callable[[can.Message], Any]] = (), log: Any = None) -> None:
        self.bus = open_bus(interface, channel, bitrate)
        self.path = f"{interface}:{channel}"
        self.log = log
        self.t_sim = 0.0
        self.queue: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self.listeners = list(listeners)
        self.counters: Counter[str] = Counter()
        self.notifier = can.Notifier(self.bus, [self._on_message], timeout=0.05)

    def set_time(self, t_sim: float) -> None:
        self.t_sim = t_sim
        if self.log is not None:
            self.log.set_time(t_sim)

    def _on_message(self, msg: can.Message) -> None:
        msg.timestamp = self.t_sim
        self.counters["rx"] += 1
        if self.log is not None:
            self.log.write(msg, self.t_sim)
        self.queue.put(msg)
        for cb in self.listeners:
            cb(msg)

    def send(self, msg: can.Message) -> bool:
        """Write without blocking (write timeout 0); False and counted if the pty is full."""
        try:
            self.bus.send(msg, timeout=0)
        except can.CanError:
            self.counters["tx_dropped"] += 1
            return False
        self.counters["tx"] += 1
        if self.log is not None:
            self.log.write(msg, self.t_sim)
        return True

    def recv(self, timeout: float | None = None) -> can.Message | None:
        try:
            return self.queue.get(timeout=timeout) if timeout else self.queue.get_nowait()
        except queue.Empty:
            return None

    def close(self) -> None:
        self.notifier.stop(timeout=1.0)
        self.bus.shutdown()

    def __enter__(self) -> CanNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SlcanClient(CanNode):
    """The satellite's end of an slcan pty (the plant's adapter or a ``tfr-hil canbus`` node)."""

    def __init__(self, path: str, listeners: Iterable[Callable[[can.Message], Any]] = (), log: Any = None) -> None:
        super().__init__("slcan", path, 500_000, listeners, log)


def open_plant_can(interface: str = "pty", channel: str | None = None, bitrate: int = 500_000,
                   log: Any = None) -> SlcanPtyServer | CanNode:
    """The plant's CAN: ``pty`` = its own slcan adapter on a pseudo-terminal (the peer opens ``.path``),
    otherwise a node on a bus through python-can (``slcan`` + a serial device or ``tfr-hil canbus``
    pty, ``socketcan``, ``virtual``)."""
    if interface == "pty":
        return SlcanPtyServer(log=log)
    return CanNode(interface, channel, bitrate, log=log)
