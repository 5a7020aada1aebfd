"""Build-time checks of the dialect: payload limit, MAVLink 2 ids, sizes of the message set, idempotence."""

from __future__ import annotations

import shutil

import pytest

from protocol import codegen

# Payload sizes by hand from the field types in tfr.xml (uint64 8, uint32/float 4, uint16 2, uint8 1 bytes):
EXPECTED_PAYLOAD = {
    "HEARTBEAT": 9,                     # MAVLink common spec
    "STATUSTEXT": 54,                   # 1 + 50 + extensions 2 + 1
    "TFR_STATE_ESTIMATE": 8 + 4 + 13 * 4 + 4 + 2 + 1 + 1,                          # 72
    "TFR_SCHEDULE_REQUEST": 8 + 4 + 13 * 4 + 48 * 2 + 2 + 1 + 1 + 1 + 1 + 3 * 4 + 4,  # 166 + extensions 16
    "TFR_SCHEDULE": 8 + 4 * 3 + 4 + 4 + 48 * 4 + 2 + 9,                             # 231
    "TFR_SCHEDULE_ACK": 8 + 4 * 4 + 3,                                              # 27
    "TFR_THRUSTER_HEALTH": 8 + 4 + 12 * 4 + 12 * 4 + 12 * 4 + 2 + 2 + 12 + 1 + 12 + 12 * 4,  # 233
    "TFR_TARGET_STATE": 8 + 4 + 13 * 8 + 13 * 8 + 1,                                # 221 (double 8)
    "TFR_CONTROLLER_SELECT": 8 + 4 + 1 + 1,                                         # 14
    "TFR_FAILURE_MASK": 8 + 4 + 2 + 1,                                              # 15
    "TFR_COMMAND_ACK": 8 + 4 * 3 + 2 + 3,                                           # 25
}


def test_message_set_payload_sizes():
    got = {i.name: i.payload_max for i in codegen.message_set()}
    assert got == EXPECTED_PAYLOAD
    assert all(i.msg_id > 255 for i in codegen.message_set() if i.name.startswith("TFR_"))


def _staged_with(tmp_path, message_xml: str):
    staged = codegen._stage_xml(tmp_path)
    text = staged.read_text().replace("  </messages>", message_xml + "\n  </messages>")
    staged.write_text(text)
    return staged


def test_oversized_message_is_rejected_before_generation(tmp_path):
    xml = _staged_with(tmp_path, '<message id="43790" name="TFR_TOO_BIG"><description>x</description>'
                                 '<field type="float[64]" name="a">x</field></message>')  # 256 bytes
    with pytest.raises(codegen.CodegenError, match="256-byte payload"):
        codegen.check_dialect(xml)


def test_low_message_id_is_rejected(tmp_path):
    xml = _staged_with(tmp_path, '<message id="200" name="TFR_LOW"><description>x</description>'
                                 '<field type="uint8_t" name="a">x</field></message>')
    with pytest.raises(codegen.CodegenError, match="ids must be > 255"):
        codegen.check_dialect(xml)


def test_generation_is_idempotent_and_complete():
    codegen.ensure_generated()
    assert codegen.up_to_date()
    assert codegen.generate() is False  # skipped: input hash unchanged
    for rel in ("tfr_mavlink.py", "c/tfr/mavlink.h", "c/tfr/mavlink_msg_tfr_schedule.h", "c/tfr_message_list.h",
                "can/tfr_can.h", "can/tfr_can.c", "can/tfr_can_list.h"):
        assert (codegen.GEN_DIR / rel).is_file(), rel
    assert shutil.which("gcc"), "gcc is needed for the C round-trip tests"


# ------------------------------------------------------------------ one source per fact (issue 11 item 10)
ROOT = codegen.GEN_DIR.parents[1]


def test_limit_that_disagrees_with_its_array_is_rejected(tmp_path):
    staged = codegen._stage_xml(tmp_path)
    staged.write_text(staged.read_text().replace('value="48" name="TFR_REQUEST_ON_TIME_SLOTS"',
                                                 'value="40" name="TFR_REQUEST_ON_TIME_SLOTS"'))
    with pytest.raises(codegen.CodegenError, match="TFR_REQUEST_ON_TIME_SLOTS = 40 but TFR_SCHEDULE_REQUEST.on_time"):
        codegen.check_dialect(staged)


def test_python_limits_are_the_dialect_enums():
    from protocol import messages as m
    from protocol.mavlink import dialect

    d = dialect()
    assert (m.VALUES_PER_PART, m.MAX_STEPS, m.MAX_PARTS, m.MAX_PENDING, m.REQUEST_ON_TIME_SLOTS) == (
        d.TFR_SCHEDULE_VALUES_PER_PART, d.TFR_SCHEDULE_MAX_STEPS, d.TFR_SCHEDULE_MAX_PARTS,
        d.TFR_SCHEDULE_MAX_PENDING, d.TFR_REQUEST_ON_TIME_SLOTS) == (48, 20, 5, 8, 48)
    assert m.ON_TIME_UNIT_S == 1e-4 and d.TFR_ON_TIME_UNITS_PER_S == 10000


def test_c_firmware_has_no_copied_limits_or_update_factor():
    """The 48 slots, the 1e-4 s unit, the 20/5/8 schedule limits come from the generated tfr/mavlink.h,
    the update factor c from the generated vehicle table (mpc_update_factor of the TOML)."""
    import re

    pats = [r"[<>]=? *48\b", r"\[48\]", r"\b48 */", r"\b1e-4\b", r"dof == 6 \? 4 : 2",
            r"#define +(SCHED_(VALUES_PER_PART|MAX_STEPS|MAX_PARTS|MAX_PENDING)|LOOP_MAX_C) +\d"]
    hits = []
    for p in sorted((ROOT / "satellite_fw").glob("*/*.[ch]")):
        if p.parent.name not in ("src", "include"):
            continue
        for n, line in enumerate(p.read_text().splitlines(), 1):
            code = re.sub(r"/\*.*?\*/|//.*", "", line)
            if any(re.search(q, code) for q in pats):
                hits.append(f"{p.name}:{n}: {line.strip()}")
    assert hits == []
