"""Run MAVProxy (PyPI) with the TFR dialect: ``python -m protocol.mavproxy [mavproxy.py options]``.

MAVProxy loads a dialect by name from ``pymavlink.dialects.v20``; the TFR dialect is generated into
``protocol/generated`` (never copied into the installed pymavlink), so this launcher registers the
generated module under ``pymavlink.dialects.v20.tfr`` and then runs MAVProxy's own ``mavproxy.py``
with ``--dialect tfr`` (MAVLink 2). Typical observer of a running link (the relay's
``--observer udpout:127.0.0.1:14550``), with the link's passphrase::

    python -m protocol.mavproxy --master udpin:127.0.0.1:14550 --cmd "set allow_unsigned 0; signing key PASSPHRASE"

``set allow_unsigned 0`` matters: by default MAVProxy also accepts frames whose signature does not
verify (pymavlink asks its allow-unsigned callback for those too).
"""

from __future__ import annotations

import os
import runpy
import shutil
import sys
from pathlib import Path


def register_dialect() -> None:
    """Make ``pymavlink.dialects.v20.tfr`` the generated TFR dialect (and MAVLink 2 the default)."""
    import pymavlink.dialects.v20 as v20

    from protocol.mavlink import dialect

    mod = dialect()
    # MAVProxy's signing module names two ardupilotmega / common ids in its allow-unsigned callback;
    # the TFR dialect has neither message, so the ids only keep that callback from raising.
    mod.__dict__.setdefault("MAVLINK_MSG_ID_RADIO", 166)
    mod.__dict__.setdefault("MAVLINK_MSG_ID_RADIO_STATUS", 109)
    sys.modules["pymavlink.dialects.v20.tfr"] = mod
    v20.tfr = mod
    os.environ["MAVLINK20"] = "1"
    os.environ["MAVLINK_DIALECT"] = "tfr"


def main(argv: list[str]) -> None:
    register_dialect()
    script = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    if not Path(script).exists():
        raise SystemExit("protocol.mavproxy: error: MAVProxy is not installed (scripts/setup.sh installs it)")
    sys.argv = [script, "--dialect", "tfr", *argv]
    runpy.run_path(script, run_name="__main__")


if __name__ == "__main__":
    main(sys.argv[1:])
