"""Build-time code generation for both wires (``python -m protocol.codegen``).

Inputs (the single sources of truth): ``protocol/tfr.xml`` (MAVLink 2 dialect,
includes pymavlink's ``common.xml``) and ``protocol/tfr.dbc`` (CAN database).
Outputs, in the gitignored ``protocol/generated/``:

- ``tfr_mavlink.py``        Python bindings (pymavlink mavgen, Python3, wire 2.0)
- ``c/tfr/mavlink.h`` ...    C headers (mavgen, C, wire 2.0)
- ``c/tfr_message_list.h``  X-macro list of the TFR message set (used by C tests)
- ``can/tfr_can.h/.c``      C pack/unpack (``cantools generate_c_source``), ``can/tfr_can_list.h``
- ``STAMP``                 sha256 of the inputs; generation is skipped when it matches

Before generating, every message of the dialect (including the included
files) is checked: MAVLink 2 payloads are limited to 255 bytes and mavgen
does not check it (a larger message yields C headers with a wrong length).
TFR messages must also have ids above 255 (MAVLink 2 only).
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import io
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

PROTOCOL_DIR = Path(__file__).resolve().parent
XML_PATH = PROTOCOL_DIR / "tfr.xml"
DBC_PATH = PROTOCOL_DIR / "tfr.dbc"
GEN_DIR = PROTOCOL_DIR / "generated"
LOCK_PATH = PROTOCOL_DIR / ".codegen.lock"
MAX_PAYLOAD = 255
"""MAVLink 2 payload limit [bytes] (the length field is one byte)."""
INCLUDED_XMLS = ("common.xml", "standard.xml", "minimal.xml")
EXTRA_MESSAGES = ("HEARTBEAT", "STATUSTEXT")
"""Standard messages that belong to the TFR message set."""


class CodegenError(RuntimeError):
    """The dialect or database is invalid, or a generator failed."""


@dataclass(frozen=True)
class MessageInfo:
    """One MAVLink message of the TFR set: id, name and payload size [bytes]."""

    msg_id: int
    name: str
    payload_max: int
    payload_min: int


def _pymavlink_dialect_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def input_hash() -> str:
    """sha256 over the inputs and tool versions that determine the outputs."""
    import cantools
    import pymavlink

    h = hashlib.sha256()
    for p in (XML_PATH, DBC_PATH, Path(__file__)):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(getattr(pymavlink, "__version__", "?").encode())
    h.update(cantools.__version__.encode())
    return h.hexdigest()


def up_to_date() -> bool:
    """True when ``generated/STAMP`` matches the current inputs."""
    stamp = GEN_DIR / "STAMP"
    return stamp.is_file() and stamp.read_text().strip() == input_hash()


def _stage_xml(dest: Path) -> Path:
    """Copy tfr.xml and the standard XMLs it includes next to each other."""
    dest.mkdir(parents=True, exist_ok=True)
    src = _pymavlink_dialect_dir()
    for name in INCLUDED_XMLS:
        shutil.copyfile(src / name, dest / name)
    shutil.copyfile(XML_PATH, dest / "tfr.xml")
    return dest / "tfr.xml"


LIMIT_ARRAYS = {"TFR_REQUEST_ON_TIME_SLOTS": ("TFR_SCHEDULE_REQUEST", "on_time"),
                "TFR_SCHEDULE_VALUES_PER_PART": ("TFR_SCHEDULE", "u")}
"""TFR_*_LIMITS entries that are the length of a message array (kept equal by check_dialect)."""


def _check_limits(xml) -> None:
    """CodegenError unless each LIMIT_ARRAYS entry of the TFR_*_LIMITS enums equals its array's length."""
    limits = {e.name: e.value for en in xml.enum if en.name.endswith("_LIMITS") for e in en.entry}
    msgs = {m.name: m for m in xml.message}
    for name, (msg, field) in LIMIT_ARRAYS.items():
        if name not in limits:
            raise CodegenError(f"the TFR_*_LIMITS enums lack {name}")
        n = next(f.array_length for f in msgs[msg].fields if f.name == field)
        if n != limits[name]:
            raise CodegenError(f"{name} = {limits[name]} but {msg}.{field} holds {n} values")


def check_dialect(xml_path: Path) -> list[MessageInfo]:
    """Parse the dialect with its includes; raise CodegenError on any violation.

    Checks: payload (``wire_length``, extensions included) <= 255 bytes for
    every message; TFR ids > 255; no duplicate ids or names. Returns the TFR
    message set (own messages plus HEARTBEAT and STATUSTEXT), sorted by id.
    """
    from pymavlink.generator import mavparse

    seen: dict[int, str] = {}
    own: set[str] = set()
    infos: dict[str, MessageInfo] = {}
    todo = [xml_path]
    done: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in done:
            continue
        done.add(path)
        with contextlib.redirect_stdout(io.StringIO()):  # mavparse prints lint warnings for common.xml
            xml = mavparse.MAVXML(str(path), mavparse.PROTOCOL_2_0)
        todo.extend(path.parent / inc for inc in xml.include)
        for m in xml.message:
            if m.id in seen and seen[m.id] != m.name:
                raise CodegenError(f"message id {m.id} used by both {seen[m.id]} and {m.name}")
            seen[m.id] = m.name
            if m.wire_length > MAX_PAYLOAD:
                raise CodegenError(
                    f"{path.name}: message {m.name} (id {m.id}) has a {m.wire_length}-byte payload;"
                    f" MAVLink 2 allows at most {MAX_PAYLOAD}"
                )
            if path == xml_path:
                _check_limits(xml)
                own.add(m.name)
                if m.id <= 255:
                    raise CodegenError(f"TFR message {m.name} has id {m.id}; ids must be > 255 (MAVLink 2)")
            infos[m.name] = MessageInfo(m.id, m.name, m.wire_length, m.wire_min_length)
    wanted = own | set(EXTRA_MESSAGES)
    return sorted((infos[n] for n in wanted), key=lambda i: i.msg_id)


def _run(cmd: list[str], cwd: Path) -> None:
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise CodegenError(f"command failed ({res.returncode}): {' '.join(cmd)}\n{res.stdout}\n{res.stderr}")


def _message_list_header(infos: list[MessageInfo]) -> str:
    lines = [
        "/* Generated by protocol/codegen.py from tfr.xml: do not edit. */",
        "/* X-macro list of the TFR message set: TFR_MSG(lower_name, UPPER_NAME, id, max_payload) */",
        "#ifndef TFR_MESSAGE_LIST_H",
        "#define TFR_MESSAGE_LIST_H",
        "#define TFR_MESSAGE_LIST(TFR_MSG) \\",
    ]
    lines += [f"    TFR_MSG({i.name.lower()}, {i.name}, {i.msg_id}, {i.payload_max}) \\" for i in infos]
    lines += ["    /* end */", "#endif", ""]
    return "\n".join(lines)


def _can_list_header() -> str:
    import cantools

    db = cantools.database.load_file(str(DBC_PATH))
    lines = [
        "/* Generated by protocol/codegen.py from tfr.dbc: do not edit. */",
        "/* X-macro list of the CAN frames: TFR_CAN_MSG(lower_name, UPPER_NAME, frame_id) */",
        "#ifndef TFR_CAN_LIST_H",
        "#define TFR_CAN_LIST_H",
        "#define TFR_CAN_LIST(TFR_CAN_MSG) \\",
    ]
    lines += [f"    TFR_CAN_MSG({m.name.lower()}, {m.name}, 0x{m.frame_id:x}) \\" for m in db.messages]
    lines += ["    /* end */", "#endif", ""]
    return "\n".join(lines)


def generate(force: bool = False, verbose: bool = False) -> bool:
    """(Re)generate all bindings into ``protocol/generated``; return True if work was done.

    Idempotent and safe to call from several processes at once (file lock;
    output is built in a temporary folder and swapped in).
    """
    if not force and up_to_date():
        return False
    with open(LOCK_PATH, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not force and up_to_date():
                return False
            digest = input_hash()
            tmp = Path(tempfile.mkdtemp(prefix=".gen-", dir=PROTOCOL_DIR))
            try:
                _generate_into(tmp, verbose)
                (tmp / "STAMP").write_text(digest + "\n")
                old = PROTOCOL_DIR / f".gen-old-{os.getpid()}"
                if GEN_DIR.exists():
                    GEN_DIR.rename(old)
                tmp.rename(GEN_DIR)
                shutil.rmtree(old, ignore_errors=True)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return True


def _generate_into(out: Path, verbose: bool) -> None:
    py = sys.executable
    xml = _stage_xml(out / "xml")
    infos = check_dialect(xml)
    _run([py, "-m", "pymavlink.tools.mavgen", "--lang=Python3", "--wire-protocol=2.0",
          f"--output={out / 'tfr_mavlink.py'}", str(xml)], out)
    (out / "c").mkdir()
    _run([py, "-m", "pymavlink.tools.mavgen", "--lang=C", "--wire-protocol=2.0",
          f"--output={out / 'c'}", str(xml)], out)
    (out / "c" / "tfr_message_list.h").write_text(_message_list_header(infos))
    (out / "can").mkdir()
    _run([py, "-m", "cantools", "generate_c_source", "--database-name", "tfr_can", "--use-round",
          "-o", str(out / "can"), str(DBC_PATH)], out)
    (out / "can" / "tfr_can_list.h").write_text(_can_list_header())
    (out / "__init__.py").write_text('"""Generated bindings (protocol/codegen.py); do not edit."""\n')
    if verbose:
        for i in infos:
            print(f"{i.msg_id:6d} {i.name:24s} payload {i.payload_min}..{i.payload_max} B")


def ensure_generated() -> None:
    """Generate on first use (fresh clone): called by the protocol modules on import."""
    if not up_to_date():
        generate()


def message_set() -> list[MessageInfo]:
    """The TFR message set with payload sizes, from the generated (staged) dialect."""
    ensure_generated()
    return check_dialect(GEN_DIR / "xml" / "tfr.xml")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="regenerate even if up to date")
    ap.add_argument("--check", action="store_true", help="only check the dialect (payload sizes, ids)")
    ap.add_argument("-v", "--verbose", action="store_true", help="print the message set")
    args = ap.parse_args(argv)
    try:
        if args.check:
            with tempfile.TemporaryDirectory() as d:
                for i in check_dialect(_stage_xml(Path(d))):
                    print(f"{i.msg_id:6d} {i.name:24s} payload {i.payload_min}..{i.payload_max} B")
            return 0
        did = generate(force=args.force, verbose=args.verbose)
    except CodegenError as e:
        print(f"codegen: error: {e}", file=sys.stderr)
        return 1
    print(f"codegen: {'generated' if did else 'up to date'}: {GEN_DIR}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
