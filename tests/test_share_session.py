"""The [zenoh] config section, the swarm CLI options and the Zenoh session built from them."""

from __future__ import annotations

import argparse
import json
import time

import pytest
from share_util import Publishing, connect_config, free_port, listen_config, wait_until

from swarm_bridge.commands.common import add_swarm_options, swarm_overrides
from swarm_bridge.config import load_config
from swarm_bridge.errors import ConfigError
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.params import ZenohConfig
from swarm_bridge.share.session import ZenohOpenError, open_session, zenoh_config


@pytest.mark.parametrize("endpoint", [
    "tcp/127.0.0.1:7447", "tcp/0.0.0.0:7447", "udp/192.168.1.10:7447", "quic/gs.local:7447",
    "tcp/[::1]:7447", "tcp/[::]:0", "tls/router.example.org:443", "ws/host:80",
    "tcp/10.0.0.1:7447#iface=wlan0", "unixsock-stream//tmp/z.sock", "serial//dev/ttyUSB0",
])
def test_good_endpoints(endpoint):
    assert load_config(None, {"zenoh.connect": [endpoint]}).zenoh.connect == (endpoint,)


@pytest.mark.parametrize("endpoint", [
    "127.0.0.1:7447", "tcp/127.0.0.1", "tcp://127.0.0.1:7447", "tcp/127.0.0.1:70000",
    "http/host:80", "tcp/:7447", "tcp/127.0.0.1:port", "",
])
def test_bad_endpoints_are_refused_clearly(endpoint):
    with pytest.raises(ConfigError, match=r"zenoh\.listen: expected .*tcp/") as info:
        load_config(None, {"zenoh.listen": [endpoint]})
    assert info.value.key == "zenoh.listen"


@pytest.mark.parametrize(("key", "value"), [
    ("zenoh.mode", "server"), ("zenoh.prefix", ""), ("zenoh.prefix", "a//b"),
    ("zenoh.prefix", "sw*"), ("zenoh.lease", 0.1), ("zenoh.lease", "inf"),
    ("zenoh.config", "/nonexistent/zenoh.json5"), ("zenoh.multicast_scouting", "yes"),
    ("zenoh.connect", "tcp/127.0.0.1:7447"),
])
def test_bad_zenoh_values(key, value):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(None, {key: value})


def test_zenoh_section_from_toml(tmp_path):
    path = tmp_path / "swarm.toml"
    path.write_text('[zenoh]\nmode = "client"\nconnect = ["tcp/10.0.0.1:7447"]\n'
                    'prefix = "lab/swarm"\nlease = 2.5\n')
    zcfg = load_config(path).zenoh
    assert zcfg == ZenohConfig(mode="client", connect=("tcp/10.0.0.1:7447",),
                               prefix="lab/swarm", lease=2.5)
    path.write_text('[zenoh]\nconect = ["tcp/10.0.0.1:7447"]\n')
    with pytest.raises(ConfigError, match=r"zenoh\.conect"):
        load_config(path)


def test_swarm_options_map_to_overrides():
    parser = argparse.ArgumentParser()
    add_swarm_options(parser)
    args = parser.parse_args(["--swarm", "alpha", "--zenoh-connect", "tcp/10.0.0.1:7447",
                              "--zenoh-connect", "tcp/10.0.0.2:7447"])
    overrides = swarm_overrides(args)
    assert overrides == {"swarm.id": "alpha",
                         "zenoh.connect": ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"],
                         "zenoh.listen": None, "zenoh.config": None}
    config = load_config(None, overrides)
    assert config.swarm.id == "alpha" and len(config.zenoh.connect) == 2
    assert args.config is None
    bare = argparse.ArgumentParser()
    add_swarm_options(bare, config=False)
    assert not hasattr(bare.parse_args([]), "config")
    assert swarm_overrides(bare.parse_args([])) == dict.fromkeys(overrides)


def _json(conf, key):
    return json.loads(conf.get_json(key))


def test_zenoh_config_defaults_and_values():
    conf = zenoh_config(ZenohConfig())
    assert _json(conf, "mode") == "peer"
    assert _json(conf, "scouting/multicast/enabled") is False
    assert _json(conf, "transport/link/tx/lease") == 10000
    conf = zenoh_config(ZenohConfig(mode="router", listen=("tcp/127.0.0.1:7447",),
                                    connect=("tcp/10.0.0.1:7447",), multicast_scouting=True,
                                    lease=2.0))
    assert _json(conf, "mode") == "router"
    assert _json(conf, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _json(conf, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    assert _json(conf, "scouting/multicast/enabled") is True
    assert _json(conf, "transport/link/tx/lease") == 2000


def test_json5_file_is_the_base(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ // a comment\n mode: "client",'
                    ' connect: { endpoints: ["tcp/10.9.9.9:7447"] },'
                    ' scouting: { multicast: { enabled: true } }, adminspace: { enabled: true } }')
    conf = zenoh_config(ZenohConfig(config=str(path)))
    assert _json(conf, "connect/endpoints") == ["tcp/10.9.9.9:7447"]   # kept: section empty
    assert _json(conf, "adminspace/enabled") is True                   # untouched key kept
    assert _json(conf, "mode") == "client"                             # the file's mode wins
    assert _json(conf, "scouting/multicast/enabled") is False
    conf = zenoh_config(ZenohConfig(config=str(path), connect=("tcp/10.0.0.1:7447",)))
    assert _json(conf, "connect/endpoints") == ["tcp/10.0.0.1:7447"]
    path.write_text("{ mode: ")
    with pytest.raises(ZenohOpenError, match=r"zenoh\.json5"):
        zenoh_config(ZenohConfig(config=str(path)))


def test_client_without_router_fails_at_once():
    start = time.monotonic()
    with pytest.raises(ZenohOpenError, match="client"):
        open_session(ZenohConfig(mode="client", connect=(f"tcp/127.0.0.1:{free_port()}",)))
    assert time.monotonic() - start < 10.0


@pytest.mark.protocol
def test_peer_started_before_its_router_connects_later():
    """A companion computer that boots before the ground station: peer mode keeps retrying."""
    port = free_port()
    with open_session(connect_config(port)) as early, SwarmBus(early, "boot") as bus_early, \
            Publishing(bus_early.member(1)):
        time.sleep(0.5)
        with open_session(listen_config(port)) as late, SwarmBus(late, "boot") as bus_late:
            elapsed = wait_until(lambda: 1 in bus_late.latest(), 15.0)
            print(f"\npeer connected {elapsed:.2f} s after its listener appeared")
