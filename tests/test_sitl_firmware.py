"""The firmware launcher's choices that need no firmware: binaries, instances, links."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from swarm_bridge.sitl import firmware
from swarm_bridge.sitl.firmware import (
    ARDUCOPTER,
    PX4,
    FirmwareMissingError,
    firmware_binary,
    instance_free,
    px4_command_links,
)


def test_unknown_kind_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown firmware 'betaflight'"):
        firmware_binary("betaflight")


def test_missing_binary_names_the_variable(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SWARM_BRIDGE_ARDUCOPTER", str(tmp_path / "nothing"))
    with pytest.raises(FirmwareMissingError, match="SWARM_BRIDGE_ARDUCOPTER"):
        firmware_binary(ARDUCOPTER)
    assert "SWARM_BRIDGE_ARDUCOPTER" in (firmware.missing_reason(ARDUCOPTER) or "")


def test_environment_variable_picks_the_build(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    binary = tmp_path / "bin" / "px4"
    binary.parent.mkdir()
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    monkeypatch.setenv("SWARM_BRIDGE_PX4", str(binary))
    assert firmware_binary(PX4) == binary.resolve()
    assert firmware.missing_reason(PX4) is None


def _fake_px4(folder: Path, content: bytes, monkeypatch: pytest.MonkeyPatch) -> Path:
    binary = folder / "px4"
    binary.write_bytes(content)
    binary.chmod(0o755)
    monkeypatch.setenv("SWARM_BRIDGE_PX4", str(binary))
    return binary


def test_a_px4_without_the_signing_code_is_said_not_to_sign(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_px4(tmp_path, b"\x7fELF MAV_SYS_ID\0MAV_PROTO_VER\0v1.16.0\0", monkeypatch)
    reason = firmware.signing_missing_reason(PX4)
    assert reason is not None and "MAV_SIGN_CFG" in reason and "v1.17" in reason


@pytest.mark.parametrize("marker", firmware.PX4_SIGNING_MARKERS)
def test_a_px4_with_the_signing_code_signs(marker: bytes, tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    _fake_px4(tmp_path, b"\x7fELF MAV_SYS_ID\0" + marker + b"\0", monkeypatch)
    assert firmware.signing_missing_reason(PX4) is None
    assert firmware.signing_missing_reason(ARDUCOPTER) is None


def test_a_busy_port_makes_the_instance_busy() -> None:
    free = next(i for i in range(50, 100) if instance_free(ARDUCOPTER, i))
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 5760 + 10 * free))
        assert not instance_free(ARDUCOPTER, free)
    assert instance_free(ARDUCOPTER, free)


def test_px4_command_links_point_at_the_binary(tmp_path: Path) -> None:
    build = tmp_path / "build" / "bin"
    build.mkdir(parents=True)
    binary = build / "px4"
    binary.write_text("")
    (build / "px4-param").write_text("px4")  # a link that was copied as a file
    links = px4_command_links(binary, tmp_path / "run")
    assert (links / "px4-param").resolve() == binary.resolve()
    assert px4_command_links(binary, tmp_path / "run") == links  # idempotent
