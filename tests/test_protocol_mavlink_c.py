"""Python -> C -> Python round trip of every TFR message, bad input and fuzzing of both parsers."""

from __future__ import annotations

import math
import struct
import subprocess

import numpy as np
import pytest

from protocol.codegen import EXTRA_MESSAGES
from protocol.codegen import message_set as _message_set
from protocol.ctest import build_mavlink_echo
from protocol.mavlink import FrameEncoder, FrameParser, Reject, SigningConfig, dialect, sim_timestamp

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(32)


@pytest.fixture(scope="module")
def echo_exe(tmp_path_factory):
    return build_mavlink_echo(tmp_path_factory.mktemp("cbuild"))


@pytest.fixture(scope="module")
def echo_san(tmp_path_factory):
    return build_mavlink_echo(tmp_path_factory.mktemp("cbuild_san"), sanitize=True)


def run_echo(exe, datagrams, key=None):
    """Feed datagrams to the C harness; return (echoed frames, stats dict)."""
    stdin = b"".join(struct.pack("<H", len(d)) + d for d in datagrams)
    args = [str(exe)] + ([key.hex()] if key else [])
    res = subprocess.run(args, input=stdin, capture_output=True, timeout=60)
    assert res.returncode == 0, res.stderr.decode()
    out, i = [], 0
    while i < len(res.stdout):
        n = struct.unpack_from("<H", res.stdout, i)[0]
        out.append(res.stdout[i + 2 : i + 2 + n])
        i += 2 + n
    line = [ln for ln in res.stderr.decode().splitlines() if ln.startswith("STATS")][-1]
    stats = {k: int(v) for k, v in (kv.split("=") for kv in line.split()[1:])}
    return out, stats


def message_set():
    return [i.name for i in _message_set()]


def random_message(name: str, rng: np.random.Generator):
    """A message with random, exactly representable field values (float32, full integer ranges)."""
    mod = dialect()
    cls = mod.mavlink_map[getattr(mod, f"MAVLINK_MSG_ID_{name}")]
    ints = {"uint8_t": (0, 2**8), "int8_t": (-(2**7), 2**7), "uint16_t": (0, 2**16), "int16_t": (-(2**15), 2**15),
            "uint32_t": (0, 2**32), "int32_t": (-(2**31), 2**31), "uint64_t": (0, 2**63), "int64_t": (-(2**62), 2**62)}
    vals = []
    for fname, ftype, alen in zip(cls.fieldnames, cls.fieldtypes, [cls.array_lengths[cls.orders[i]]
                                                                   for i in range(len(cls.fieldnames))], strict=True):
        def one(ftype=ftype):
            if ftype in ("float", "double"):
                return float(np.float32(rng.normal(0, 10)))
            lo, hi = ints[ftype]
            return int(rng.integers(lo, hi, dtype=np.int64)) if hi <= 2**63 else int(rng.integers(0, 2**63))
        if ftype == "char":
            vals.append(bytes(rng.choice(list(b"abcXYZ 019"), size=int(alen))).rstrip(b" ") or b"x")
        elif fname == "mavlink_version":
            vals.append(3)  # HEARTBEAT: C pack sets the protocol version itself
        elif alen:
            vals.append([one() for _ in range(alen)])
        else:
            vals.append(one())
    return cls(*vals)


def fields_equal(a, b) -> bool:
    for f in a.fieldnames:
        va, vb = getattr(a, f), getattr(b, f)
        va, vb = (va if isinstance(va, list) else [va]), (vb if isinstance(vb, list) else [vb])
        for x, y in zip(va, vb, strict=True):
            if isinstance(x, float) and math.isnan(x):
                if not (isinstance(y, float) and math.isnan(y)):
                    return False
            elif x != y:
                return False
    return True


def test_message_set_covers_own_messages_and_standard_ones():
    names = message_set()
    assert set(EXTRA_MESSAGES) <= set(names)
    assert {"TFR_STATE_ESTIMATE", "TFR_SCHEDULE_REQUEST", "TFR_SCHEDULE", "TFR_SCHEDULE_ACK",
            "TFR_THRUSTER_HEALTH"} <= set(names)


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_round_trip_every_message_python_c_python(echo_exe, signed):
    rng = np.random.default_rng(6)
    key = KEY if signed else None
    sig = SigningConfig(KEY) if signed else None
    enc = FrameEncoder(1, 1, sig)
    originals, frames = [], []
    for t, name in enumerate(message_set() * 3):
        m = random_message(name, rng)
        if name == "TFR_SCHEDULE" and t % 2:
            m.u[40:] = [math.nan] * 8  # NaN payload entries must survive bit-exactly
        originals.append(m)
        frames.append(enc.encode(m, 1.0 + t))
    echoed, stats = run_echo(echo_exe, frames, key)
    assert stats["ok"] == len(frames) and sum(stats.values()) == len(frames), stats
    parser = FrameParser(SigningConfig(KEY) if signed else None)
    back = []
    for f in echoed:
        good, bad = parser.parse(f)
        assert not bad, bad
        assert good[0].signed is signed
        back.append(good[0].msg)
    assert len(back) == len(originals)
    for orig, got in zip(originals, back, strict=True):
        assert got.get_type() == orig.get_type()
        assert got.get_srcSystem() == 200
        ref = FrameParser(None).parse(orig.pack(dialect().MAVLink(None)))[0][0].msg  # what Python itself decodes
        assert fields_equal(ref, got), (orig.get_type(), ref, got)
        for f in orig.fieldnames:  # and the values are exactly the ones put in
            if f != "text":
                assert fields_equal_one(getattr(orig, f), getattr(got, f)), (orig.get_type(), f)


def fields_equal_one(x, y) -> bool:
    xs, ys = (x if isinstance(x, list) else [x]), (y if isinstance(y, list) else [y])
    pairs = zip(xs, ys, strict=True)
    return all((isinstance(a, float) and math.isnan(a) and math.isnan(b)) or a == b for a, b in pairs)


def _heartbeat():
    return dialect().MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)


def _sched_ack():
    return dialect().MAVLink_tfr_schedule_ack_message(1, 2, 3, 4, 5, 0, 1, 0)


def _frame_unknown_id() -> bytes:
    """A well-formed MAVLink 2 frame with msgid 0x7FFFFF (CRC with CRC_EXTRA 0)."""
    hdr = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0xFF, 0xFF, 0x7F]) + b"\x05"
    crc = dialect().x25crc(hdr[1:])
    crc.accumulate(b"\x00")
    return hdr + struct.pack("<H", crc.crc)


def bad_inputs(signed: bool):
    """(name, datagrams, expected Python Reject, expected C stats key)."""
    sig = SigningConfig(KEY) if signed else None
    enc = FrameEncoder(1, 1, sig)
    good = enc.encode(_sched_ack(), 10.0)
    flipped = bytearray(good)
    flipped[12] ^= 0x40
    cases = [
        ("truncated", [good[:-3]], Reject.TRUNCATED, "truncated"),
        ("wrong_crc", [bytes(flipped)], Reject.BAD_CRC, "bad_crc"),
        ("unknown_msgid", [_frame_unknown_id()], Reject.UNKNOWN_MSGID, "unknown_msgid"),
        ("garbage", [b"\x01\x02\x03"], Reject.BAD_MAGIC, "bad_magic"),
    ]
    if signed:
        wrong = FrameEncoder(1, 1, SigningConfig(OTHER_KEY)).encode(_sched_ack(), 10.0)
        unsigned = FrameEncoder(1, 1, None).encode(_sched_ack(), 10.0)
        replay = [enc.encode(_heartbeat(), 11.0)] * 2
        sched = FrameEncoder(1, 1, None).encode(random_message("TFR_SCHEDULE", np.random.default_rng(1)), 12.0)
        cases += [
            ("wrong_signature", [wrong], Reject.BAD_SIGNATURE, "bad_signature"),
            ("unsigned_ack", [unsigned], Reject.UNSIGNED, "unsigned"),
            ("unsigned_schedule", [sched], Reject.UNSIGNED, "unsigned"),
            ("replay", replay, Reject.REPLAY, "replay"),
        ]
    return cases


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
def test_bad_input_is_rejected_and_counted_by_both_parsers(echo_exe, signed):
    for name, datagrams, reason, c_key in bad_inputs(signed):
        parser = FrameParser(SigningConfig(KEY) if signed else None)
        accepted = sum(len(parser.parse(d)[0]) for d in datagrams)
        assert parser.counters.rejected[reason] == 1, (name, parser.counters)
        assert accepted == len(datagrams) - 1, name  # replay: the first copy is fine
        _, stats = run_echo(echo_exe, datagrams, KEY if signed else None)
        assert stats[c_key] == 1, (name, stats)
        assert stats["ok"] == len(datagrams) - 1, (name, stats)


def test_unsigned_schedule_rejection_is_counted_per_message():
    parser = FrameParser(SigningConfig(KEY, accept_unsigned=frozenset({0})))
    sched = FrameEncoder(1, 1, None).encode(random_message("TFR_SCHEDULE", np.random.default_rng(2)), 1.0)
    hb = FrameEncoder(1, 1, None).encode(_heartbeat(), 1.0)
    assert parser.parse(sched)[0] == [] and len(parser.parse(hb)[0]) == 1
    assert parser.counters.rejected_by_msg[(Reject.UNSIGNED, "TFR_SCHEDULE")] == 1
    assert parser.counters.unsigned_accepted == 1
    with pytest.raises(ValueError, match="must be signed"):
        SigningConfig(KEY, accept_unsigned=frozenset({dialect().MAVLINK_MSG_ID_TFR_SCHEDULE}))


def test_forged_frame_does_not_advance_the_replay_window():
    # A frame with a bad signature and a huge timestamp must not lock the stream out.
    parser = FrameParser(SigningConfig(KEY))
    forged = FrameEncoder(1, 1, SigningConfig(OTHER_KEY)).encode(_heartbeat(), 1e6)
    assert parser.parse(forged)[0] == []
    ok = FrameEncoder(1, 1, SigningConfig(KEY)).encode(_heartbeat(), 2.0)
    assert len(parser.parse(ok)[0]) == 1


def test_signing_timestamp_is_sim_time_in_10us_units():
    # MAVLink signing spec: 10 us units since 2015-01-01 00:00 UTC (Unix 1420070400).
    assert sim_timestamp(0.0) == 0
    assert sim_timestamp(1.23456) == 123456
    assert sim_timestamp(0.0, epoch_s=1420070401.0) == 100_000
    frame = FrameEncoder(1, 1, SigningConfig(KEY)).encode(_heartbeat(), 12.5)
    assert int.from_bytes(frame[-12:-6], "little") == 1_250_000
    with pytest.raises(ValueError, match="sim time"):
        sim_timestamp(-1.0)


def test_oversized_payload_frame_is_rejected():
    enc = FrameEncoder(1, 1, None)
    frame = bytearray(enc.encode(_sched_ack(), 0.0))
    body = bytes(frame[:10]) + bytes(range(40))
    body = bytes([0xFD, 40]) + body[2:]
    crc = dialect().x25crc(body[1:])
    crc.accumulate(bytes([dialect().MAVLink_tfr_schedule_ack_message.crc_extra]))
    parser = FrameParser(None)
    assert parser.parse(body + struct.pack("<H", crc.crc))[0] == []
    assert parser.counters.rejected[Reject.BAD_LENGTH] == 1


def _fuzz_datagrams(seed: int, n: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    enc = FrameEncoder(1, 1, SigningConfig(KEY))
    names = message_set()
    out = []
    for i in range(n):
        if i % 2:
            out.append(rng.integers(0, 256, size=int(rng.integers(0, 300)), dtype=np.uint8).tobytes())
        else:  # mutate a valid frame: flip bytes, cut, or splice random bytes in
            f = bytearray(enc.encode(random_message(names[i % len(names)], rng), 1.0 + i))
            for _ in range(int(rng.integers(1, 4))):
                f[int(rng.integers(0, len(f)))] = int(rng.integers(0, 256))
            if rng.random() < 0.3:
                f = f[: int(rng.integers(0, len(f)))]
            out.append(bytes(f))
    return out


def test_fuzz_python_parser_never_raises():
    datagrams = _fuzz_datagrams(42, 3000)
    parser = FrameParser(SigningConfig(KEY))
    n_good = sum(len(parser.parse(d)[0]) for d in datagrams)
    assert parser.counters.accepted == n_good
    assert parser.counters.total_rejected() > 1000  # random input is overwhelmingly refused


def test_fuzz_c_parser_under_sanitizers(echo_san):
    datagrams = _fuzz_datagrams(43, 3000)
    _, stats = run_echo(echo_san, datagrams, KEY)  # returncode 0: no ASan/UBSan report
    assert sum(v for k, v in stats.items() if k != "ok") > 1000
