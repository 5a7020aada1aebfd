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
    "TFR_SCHEDULE_REQUEST": 8 + 4 + 13 * 4 + 48 * 2 + 2 + 1 + 1 + 1 + 1,           # 166
    "TFR_SCHEDULE": 8 + 4 * 3 + 4 + 4 + 48 * 4 + 2 + 9,                             # 231
    "TFR_SCHEDULE_ACK": 8 + 4 * 4 + 3,                                              # 27
    "TFR_THRUSTER_HEALTH": 8 + 4 + 12 * 4 + 12 * 4 + 12 * 4 + 2 + 2 + 12 + 1,       # 173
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
