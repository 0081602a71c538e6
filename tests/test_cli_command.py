"""``swarm-bridge command`` end to end: a subprocess sends, a SwarmBus here receives."""

from __future__ import annotations

import subprocess

import pytest
from share_util import free_port, listen_config, subprocess_env, swarm_bridge_cmd, wait_until

from swarm_bridge.cli import main
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.session import open_session

pytestmark = pytest.mark.protocol


def _command(port: int, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        swarm_bridge_cmd("command", *args, "--swarm", "cmd", "--zenoh-connect",
                         f"tcp/127.0.0.1:{port}"),
        capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)


def test_commands_reach_a_bus_once_each():
    port = free_port()
    with open_session(listen_config(port)) as session, SwarmBus(session, "cmd") as bus:
        start = _command(port, "start")
        assert start.returncode == 0, start.stderr
        assert "sent start" in start.stdout
        goto = _command(port, "goto", "40,-12.5", "--repeat", "5", "--interval", "0.02")
        assert goto.returncode == 0, goto.stderr
        wait_until(lambda: bus.command_cursor() == 2, 10.0)
        cmds, cursor = bus.commands_since(0)
        assert [c.kind for c in cmds] == ["start", "goto"]
        assert cmds[0].target is None and cmds[1].target == (40.0, -12.5)
        assert cursor == 2 and bus.stats.commands == 2   # 3 + 5 publications, de-duplicated


def test_no_subscriber_exits_1():
    port = free_port()
    with open_session(listen_config(port)):
        proc = _command(port, "land", "--wait", "0.5")
    assert proc.returncode == 1
    assert "no subscriber on swarm/cmd/command" in proc.stderr


@pytest.mark.parametrize(("args", "message"), [
    (["goto"], "goto needs a target"),
    (["goto", "40"], "X,Y"),
    (["goto", "nan,3"], "X,Y"),
    (["hold", "1,2"], "takes no target"),
    (["fly"], "invalid choice"),
])
def test_bad_arguments(args, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(["command", *args])
    assert info.value.code == 2
    assert message in capsys.readouterr().err
