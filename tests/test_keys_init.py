"""``swarm-bridge keys init``: certificates, MAVLink keys and the Zenoh configs it writes."""

from __future__ import annotations

import ipaddress
import json
import stat

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID

import mavsign
from swarm_bridge.cli import main
from swarm_bridge.keys.init import init_keys, parse_id_range, parse_tls_endpoint
from swarm_bridge.keys.pki import common_name


def _json5(path):
    text = path.read_text()
    assert text.startswith("// ")
    return json.loads(text.split("\n", 1)[1])


def _cert(path):
    return x509.load_pem_x509_certificate(path.read_bytes())


@pytest.fixture
def keyset(tmp_path):
    return init_keys(tmp_path / "keys", swarm="alpha", agents=[1, 2, 3], operators=2,
                     router=parse_tls_endpoint("tls/10.0.0.5:7448"), names=("gs.local",))


def test_identities_and_their_certificates(keyset):
    d = keyset.directory
    assert sorted(keyset.agents) == [1, 2, 3] and sorted(keyset.operators) == [1, 2]
    ca = _cert(d / "ca.pem")
    for cn in ("agent-1", "agent-2", "agent-3", "operator-1", "operator-2", "router"):
        cert = _cert(d / f"{cn}.pem")
        assert common_name(d / f"{cn}.pem") == cn
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)
        assert stat.S_IMODE((d / f"{cn}.key").stat().st_mode) == 0o600
    san = _cert(d / "router.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert set(san.get_values_for_type(x509.IPAddress)) == {
        ipaddress.ip_address("10.0.0.5"), ipaddress.ip_address("127.0.0.1")}
    assert set(san.get_values_for_type(x509.DNSName)) == {"gs.local", "localhost"}
    usage = _cert(d / "agent-1.pem").extensions.get_extension_for_class(
        x509.ExtendedKeyUsage).value
    assert ExtendedKeyUsageOID.CLIENT_AUTH in usage
    assert ExtendedKeyUsageOID.SERVER_AUTH not in usage


def test_mavlink_keys_are_distinct_64_hex_lines(keyset):
    keys = {sysid: mavsign.read_key(path) for sysid, path in keyset.mavlink.items()}
    assert sorted(keys) == [1, 2, 3] and len(set(keys.values())) == 3
    text = keyset.mavlink[2].read_text()
    assert text == keys[2].hex() + "\n" and len(text.strip()) == 64


def test_router_config_listens_with_mtls_and_acl(keyset):
    conf = _json5(keyset.router)
    assert conf["mode"] == "router"
    assert conf["listen"]["endpoints"] == ["tls/10.0.0.5:7448"]
    tls = conf["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True and tls["root_ca_certificate"].endswith("/ca.pem")
    assert conf["transport"]["link"]["protocols"] == ["tls"]
    acl = conf["access_control"]
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    policies = {p["id"]: p for p in acl["policies"]}
    assert rules["state-2"]["key_exprs"] == ["swarm/alpha/state/2"]
    assert rules["state-2"]["messages"] == ["put"]
    assert rules["alive-2"]["key_exprs"] == ["swarm/alpha/alive/2"]
    assert rules["alive-2"]["messages"] == ["liveliness_token"]
    assert policies["agent-2"] == {"id": "agent-2", "rules": ["state-2", "alive-2"],
                                   "subjects": ["agent-2"]}
    assert policies["operators"]["subjects"] == ["operator-1", "operator-2"]
    assert rules["command"]["key_exprs"] == ["swarm/alpha/command"]
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects["agent-3"] == ["agent-3"]


def test_client_configs_only_connect_to_the_router(keyset):
    conf = _json5(keyset.agents[3])
    assert conf["mode"] == "client"
    assert conf["connect"] == {"endpoints": ["tls/10.0.0.5:7448"], "exit_on_failure": True}
    assert conf["listen"]["endpoints"] == []
    assert conf["scouting"]["gossip"]["enabled"] is False
    tls = conf["transport"]["link"]["tls"]
    assert tls["connect_certificate"].endswith("/agent-3.pem")
    assert tls["connect_private_key"].endswith("/agent-3.key") and tls["enable_mtls"] is True
    assert _json5(keyset.operators[1])["transport"]["link"]["tls"][
        "connect_certificate"].endswith("/operator-1.pem")


def test_unspecified_router_host_connects_to_the_first_name(tmp_path):
    ks = init_keys(tmp_path, swarm="s", agents=[1], operators=0,
                   router=parse_tls_endpoint("tls/0.0.0.0:7447"), names=("192.168.1.10",))
    assert _json5(ks.router)["listen"]["endpoints"] == ["tls/0.0.0.0:7447"]
    assert _json5(ks.agents[1])["connect"]["endpoints"] == ["tls/192.168.1.10:7447"]
    with pytest.raises(ValueError, match="--name"):
        init_keys(tmp_path / "b", swarm="s", agents=[1], operators=0,
                  router=parse_tls_endpoint("tls/0.0.0.0:7447"))


def test_never_overwrites_keys(keyset):
    with pytest.raises(FileExistsError, match="already holds a CA"):
        init_keys(keyset.directory, swarm="alpha", agents=[1], operators=0,
                  router=parse_tls_endpoint("tls/127.0.0.1:7447"))


@pytest.mark.parametrize(("text", "ids"), [("1-10", list(range(1, 11))), ("3", [3]),
                                            ("1-3,7, 9", [1, 2, 3, 7, 9]), ("255", [255])])
def test_id_ranges(text, ids):
    assert parse_id_range(text) == ids


@pytest.mark.parametrize("text", ["", "0", "5-2", "1-256", "a", "1,,2", "-3"])
def test_bad_id_ranges(text):
    with pytest.raises(ValueError, match="ids"):
        parse_id_range(text)


@pytest.mark.parametrize("text", ["tcp/127.0.0.1:7447", "tls/127.0.0.1", "tls/host:0",
                                  "tls/host:70000", "tls/[zz]:7447", "127.0.0.1:7447"])
def test_bad_router_endpoints(text):
    with pytest.raises(ValueError):
        parse_tls_endpoint(text)


def test_ipv6_endpoint_round_trip():
    assert str(parse_tls_endpoint("tls/[::1]:7447")) == "tls/[::1]:7447"


def test_cli_init_and_refusals(tmp_path, capsys):
    out = tmp_path / "k"
    assert main(["keys", "init", str(out), "--swarm", "beta", "--agents", "1-2",
                 "--operators", "1", "--router", "tls/127.0.0.1:7447"]) == 0
    assert "2 agents" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("*.json5")) == [
        "agent-1.json5", "agent-2.json5", "operator-1.json5", "router.json5"]
    assert main(["keys", "init", str(out), "--swarm", "beta", "--agents", "1",
                 "--router", "tls/127.0.0.1:7447"]) == 1
    assert "already holds a CA" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["keys", "init", str(tmp_path / "x"), "--swarm", "b", "--agents", "1",
              "--router", "tcp/127.0.0.1:7447"])
    assert info.value.code == 2
    assert "tls/HOST:PORT" in capsys.readouterr().err


def test_cli_provision_refuses_a_bad_key_file(tmp_path, capsys):
    bad = tmp_path / "bad.key"
    bad.write_text("1234\n")
    assert main(["keys", "provision", "--mavlink", "udpout:127.0.0.1:9", "--key",
                 str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err


def test_a_host_identity_may_do_what_its_agents_may(tmp_path):
    ks = init_keys(tmp_path, swarm="s", agents=[1, 2, 3, 4], operators=1,
                   router=parse_tls_endpoint("tls/127.0.0.1:7447"), hosts={0: [1, 2], 1: [3, 4]})
    assert sorted(ks.hosts) == [0, 1]
    assert common_name(tmp_path / "host-1.pem") == "host-1"
    acl = _json5(ks.router)["access_control"]
    policies = {p["id"]: p for p in acl["policies"]}
    assert policies["host-0"]["rules"] == ["host-0-statistics", "state-1", "alive-1",
                                           "state-2", "alive-2"]
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["host-1-statistics"]["key_exprs"] == ["swarm/s/sitl/worker/1"]
    with pytest.raises(ValueError, match="not among the agents"):
        init_keys(tmp_path / "x", swarm="s", agents=[1], operators=0,
                  router=parse_tls_endpoint("tls/127.0.0.1:7447"), hosts={0: [1, 9]})
