"""protocol: both wires of the testbed, each from one source of truth.

Sources: ``tfr.xml`` (MAVLink 2 dialect, satellite <-> ground) and ``tfr.dbc`` (CAN,
plant <-> firmware). ``python -m protocol.codegen`` generates Python and C bindings
into the gitignored ``protocol/generated/`` (skipped when the input hash matches; also
run lazily on first import, so a fresh clone works). It refuses any message whose
payload exceeds 255 bytes.

Message set (MAVLink 2 payload bytes, untrimmed; ids > 255 so MAVLink 2 only)::

    HEARTBEAT 0 (9)  STATUSTEXT 253 (51..54)  TFR_STATE_ESTIMATE 43700 (72)
    TFR_SCHEDULE_REQUEST 43701 (182)  TFR_SCHEDULE 43702 (231, one part = 48 values)
    TFR_SCHEDULE_ACK 43703 (27)  TFR_THRUSTER_HEALTH 43704 (233)
    commands: TFR_TARGET_STATE 43720 (221)  TFR_CONTROLLER_SELECT 43721 (14)
    TFR_FAILURE_MASK 43722 (15)  TFR_COMMAND_ACK 43723 (25)

Signing and keys
    Signing is on by default: every endpoint is built with a ``SigningConfig`` (pass ``None`` only in
    tests). The shared secret is 32 random bytes written by ``write_key_file(path)`` as 64 hex chars,
    mode 0600; ``load_key_file`` refuses group/world-accessible or malformed files. Create one key per
    run (e.g. in the run's output folder) and give its path to the satellite and the ground station;
    never commit keys. The C firmware loads the same hex file into ``mavlink_signing_t.secret_key``
    with ``accept_unsigned_callback = NULL``. Both sides reject and count unsigned, badly signed,
    replayed (timestamp not newer than the stream's last) and stale frames (``Reject``); schedules
    are never accepted unsigned. Timestamps are sim time in 10 us units plus ``epoch_s``: pick a
    per-run ``epoch_s`` (same on both sides) if a key is reused across runs, so old recordings are
    refused as stale.

API for the HIL loop (all times are SIMULATION time, seconds unless named *_us):

MAVLink (``protocol.mavlink``, ``protocol.messages``)
    ``dialect()`` -> generated pymavlink module.
    ``write_key_file(path)`` / ``load_key_file(path)`` (32-byte key, hex, mode 0600 enforced);
    ``SigningConfig(key, link_id=0, epoch_s=..., accept_unsigned=frozenset())``.
    ``MavlinkEndpoint(sysid, compid, signing, port=0, peer=None, tlog=None, conn=None)``: UDP on
    127.0.0.1, or ``conn`` a connection string (``protocol.connection``: udpin:, udpout:, tcpin:,
    tcp:, serial:); keys also ``key_from_passphrase`` / ``load_passphrase_file`` (SHA-256, MAVProxy's);
    ``.address``, ``.peer``, ``.send(msg, t_sim)``, ``.poll(t_sim) -> [Received]``,
    ``.counters`` (accepted, ``rejected[Reject]``, ``rejected_by_msg[(Reject, name)]``), ``.close()``.
    Signing timestamps = sim time in 10 us units (+ ``epoch_s`` offset): replay-safe in lockstep.
    ``FrameParser`` / ``FrameEncoder`` do the same without a socket (in-process, relays, fuzzing).
    Typed messages: ``StateEstimate``, ``ScheduleRequest``, ``ScheduleAck`` (``to_message()`` /
    ``from_message()``), ``Schedule`` + ``encode_schedule(s) -> [TFR_SCHEDULE parts]``,
    ``ScheduleAssembler(vehicle, u_max, failed_mask).add(msg, k_now) -> Outcome | None``,
    ``.expire(k_now)``; nack codes ``ScheduleResult``.

CAN (``protocol.can_bus``)
    ``CanCodec().encode(name, signals, t_sim) -> can.Message``, ``.decode(msg) -> (name, signals)``,
    ``.encode_thruster_command(k, on_time_s)``.
    ``SlcanPtyServer(listeners, log)`` (plant side; ``.path``, ``.send``, ``.recv``, ``.set_time``),
    ``SlcanClient(path, listeners, log)`` (firmware twin; Notifier reader, non-blocking send),
    ``open_client_bus(path)`` (plain python-can bus).

Link (``protocol.link_emulator``)
    ``LinkEmulator(up=LinkConfig(...), down=LinkConfig(...), seed)``: ``submit(direction, data, t_sim)``,
    ``deliverable(t_sim)``, ``next_delivery_time()``, ``counters``, ``summary()``.
    ``LinkRelay(emulator, port_a, port_b)`` between two UDP endpoints; as a process:
    ``python -m protocol.link_emulator --seed N --config JSON`` (prints its ports as JSON;
    control datagrams ``T<f64 sim time>`` advance, ``S`` stats, ``Q`` quit).

Logs (``protocol.logs``)
    ``TlogWriter(path).write(frame, t_sim)`` (pymavlink .tlog), ``CanLogWriter(path)`` (python-can
    ``.log``/``.asc``/``.csv``, a ``can.Listener``); both flush per frame.
    ``python -m protocol.logs mavlogdump FILE.tlog`` runs pymavlink's mavlogdump.py with the dialect.
"""
