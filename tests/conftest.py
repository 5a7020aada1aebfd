"""Shared test helpers: every process a HIL test starts must be gone when the test ends, pass or fail."""

from __future__ import annotations

import os
import signal

import pytest


def _alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@pytest.fixture(autouse=True)
def _hil_processes_reaped(request):
    """For tests/test_hil_*, tests/test_firmware_* and tests/test_console*: kill (by process group, never
    by name) and report any child left behind."""
    if not request.node.path.name.startswith(("test_hil_", "test_firmware_", "test_console")):
        yield
        return
    from testbed.hil import orchestrator

    before = len(orchestrator.STARTED)
    yield
    left = [p for p in orchestrator.STARTED[before:] if _alive(p)]
    for p in left:
        try:
            os.killpg(p, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert not left, f"processes still alive after the test: {left}"


@pytest.fixture
def signed_link():
    """A Zenoh session (peer, loopback) and a signed MAVLink endpoint pair, ground (255/190) and
    satellite (1/1), sharing one key: (zenoh, ground, sat). Everything is closed on exit."""
    from protocol.bus import open_zenoh
    from protocol.mavlink import MavlinkEndpoint, SigningConfig
    from testbed.hil.orchestrator import free_port

    key = bytes(range(32))
    z = open_zenoh(listen=[f"tcp/127.0.0.1:{free_port()}"], mode="peer")
    ground = MavlinkEndpoint(255, 190, SigningConfig(key, link_id=2))
    sat = MavlinkEndpoint(1, 1, SigningConfig(key, link_id=1), peer=ground.address)
    ground.peer = sat.address
    try:
        yield z, ground, sat
    finally:
        sat.close()
        ground.close()
        z.close()
