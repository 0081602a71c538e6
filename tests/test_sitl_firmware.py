"""The firmware launcher's choices that need no firmware: binaries, instances, links."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from swarm_bridge.sitl import firmware
from swarm_bridge.sitl.firmware import (
    ARDUCOPTER,
    PX4,
    FirmwareMissingError,
    claim_instances,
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


@pytest.fixture
def all_free(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every instance's ports free, whatever firmware runs on the machine: the claims
    then depend on the locks alone."""
    monkeypatch.setattr(firmware, "instance_free", lambda kind, instance: True)


def test_claims_get_different_instances_until_released(tmp_path: Path, all_free: None) -> None:
    first = claim_instances(PX4, 3, tmp_path)
    second = claim_instances(PX4, 3, tmp_path)
    assert first.instances == [0, 1, 2] and second.instances == [3, 4, 5]
    first.release()
    first.release()  # idempotent
    third = claim_instances(PX4, 3, tmp_path)
    assert third.instances == [0, 1, 2]
    second.release()
    third.release()


def test_px4_has_ten_instances_and_a_failed_claim_holds_none(tmp_path: Path,
                                                             all_free: None) -> None:
    held = claim_instances(PX4, 8, tmp_path)
    with pytest.raises(OSError, match="no 3 free px4 instance numbers of 10"):
        claim_instances(PX4, 3, tmp_path)
    assert claim_instances(PX4, 2, tmp_path).instances == [8, 9]
    with pytest.raises(OSError, match="no 11 free px4"):
        claim_instances(PX4, 11, tmp_path, wait=60.0)  # more than there are: no wait
    held.release()


def test_a_claim_waits_for_numbers_given_back(tmp_path: Path, all_free: None) -> None:
    held = claim_instances(PX4, 9, tmp_path)
    timer = threading.Timer(1.0, held.release)
    timer.start()
    try:
        claim = claim_instances(PX4, 3, tmp_path, wait=60.0)
    finally:
        timer.join()
    assert claim.instances == [0, 1, 2]
    claim.release()


def test_a_claim_passes_over_a_busy_instance(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(firmware, "instance_free", lambda kind, instance: instance != 1)
    claim = claim_instances(ARDUCOPTER, 2, tmp_path)
    assert claim.instances == [0, 2]
    claim.release()


@pytest.mark.parametrize("text", ["soon", "-1", "nan", "inf"])
def test_a_bad_instance_wait_is_refused_naming_the_variable(
        text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(firmware.INSTANCE_WAIT_ENV, text)
    with pytest.raises(ValueError, match="SWARM_BRIDGE_INSTANCE_WAIT"):
        firmware.instance_wait()
    monkeypatch.setenv(firmware.INSTANCE_WAIT_ENV, "2.5")
    assert firmware.instance_wait() == 2.5


CLAIMANT = """
import sys
from pathlib import Path
from swarm_bridge.sitl import firmware
firmware.instance_free = lambda kind, instance: True
claim = firmware.claim_instances(sys.argv[1], 3, Path(sys.argv[2]))
print(*claim.instances, flush=True)
sys.stdin.read()
"""


@pytest.mark.protocol
@pytest.mark.parametrize("kind", [ARDUCOPTER, PX4])
def test_processes_claiming_at_once_get_disjoint_instances(kind: str, tmp_path: Path,
                                                           all_free: None) -> None:
    claimants = [subprocess.Popen([sys.executable, "-c", CLAIMANT, kind, str(tmp_path)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
                 for _ in range(3)]
    try:
        claimed = [claimant.stdout.readline().split() for claimant in claimants]
        assert all(len(c) == 3 for c in claimed), claimed
        assert len({i for c in claimed for i in c}) == 9, claimed
        if kind == PX4:  # three processes hold nine of PX4's ten
            with pytest.raises(OSError, match="no 2 free"):
                claim_instances(PX4, 2, tmp_path)
    finally:
        for claimant in claimants:
            claimant.communicate("", timeout=30)
    claim_instances(kind, 9, tmp_path).release()  # processes that ended hold none


def test_px4_command_links_point_at_the_binary(tmp_path: Path) -> None:
    build = tmp_path / "build" / "bin"
    build.mkdir(parents=True)
    binary = build / "px4"
    binary.write_text("")
    (build / "px4-param").write_text("px4")  # a link that was copied as a file
    links = px4_command_links(binary, tmp_path / "run")
    assert (links / "px4-param").resolve() == binary.resolve()
    assert px4_command_links(binary, tmp_path / "run") == links  # idempotent
