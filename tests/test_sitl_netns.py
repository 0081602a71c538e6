"""``sitl --join`` across hosts, made of Linux network namespaces: the router in one, each
part of the swarm in its own, joined by veth pairs; one part's link loses 20 % of its
packets each way (nftables ``numgen random``: this kernel has no netem).

Every name and address here is made for the test run (namespaces ``sb<tag>-r|a|b``, a
random 10.x.y.0/24) and removed in the fixture's teardown, with the namespaces' processes.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from share_util import swarm_bridge_cmd
from sitl_join_support import (
    Process,
    check_one_flock,
    fly_joined_swarm,
    make_parts,
    processes_mentioning,
    stop_routers,
)

pytestmark = pytest.mark.protocol

DURATION = 45.0
"""s of flocking: the lossy part's neighbour states arrive late and in bursts."""
LOSS_PERCENT = 20
ROUTER_PORT = 7447
"""The router's port in its own namespace (free there by construction)."""
NFT_TABLE = "sb_loss"


def run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(argv), capture_output=True, text=True, timeout=30, check=False)


def must(*argv: str) -> str:
    done = run(*argv)
    assert done.returncode == 0, f"{' '.join(argv)}: {done.stderr}"
    return done.stdout


@dataclass(frozen=True)
class Hosts:
    """Three namespaces: ``router`` linked to ``a`` and to ``b`` by a veth pair each."""

    router: str
    a: str
    b: str
    link_a: str
    """The interface of part a's end of its link (in namespace ``a``)."""
    router_a: str
    """The router's address on part a's link."""
    router_b: str
    """The router's address on part b's link."""

    def exec_in(self, ns: str) -> tuple[str, ...]:
        return ("ip", "netns", "exec", ns)


def loss_ruleset(interface: str, percent: int) -> str:
    """An nftables table that counts every packet through ``interface`` each way and drops
    ``percent`` % of them at random."""
    chains = []
    for chain, hook, match in (("input", "input", "iifname"), ("output", "output", "oifname")):
        chains.append(
            f"  chain {chain} {{\n"
            f"    type filter hook {hook} priority 0; policy accept;\n"
            f'    {match} "{interface}" counter\n'
            f'    {match} "{interface}" numgen random mod 100 < {percent} counter drop\n'
            f"  }}\n")
    return f"table inet {NFT_TABLE} {{\n{''.join(chains)}}}\n"


def loss_counters(ns: str) -> dict[str, int]:
    """Packets seen and dropped by the loss table in ``ns``, from ``nft -j list ruleset``."""
    ruleset = json.loads(must("ip", "netns", "exec", ns, "nft", "-j", "list", "ruleset"))
    seen = dropped = 0
    for item in ruleset["nftables"]:
        rule = item.get("rule")
        if rule is None or rule["table"] != NFT_TABLE:
            continue
        counter = next(e["counter"] for e in rule["expr"] if "counter" in e)
        if any("drop" in e for e in rule["expr"]):
            dropped += counter["packets"]
        else:
            seen += counter["packets"]
    return {"packets": seen, "dropped": dropped}


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (ip netns)")
    if shutil.which("nft") is None:
        pytest.skip("nftables is not installed (apt-get install nftables)")
    tag = secrets.token_hex(4)
    names = {role: f"sb{tag}-{role}" for role in ("r", "a", "b")}
    subnet = f"10.{secrets.randbelow(256)}.{secrets.randbelow(256)}"
    created: list[str] = []
    try:
        for ns in names.values():
            done = run("ip", "netns", "add", ns)
            if done.returncode != 0:
                pytest.skip(f"ip netns add is not permitted here: {done.stderr.strip()}")
            created.append(ns)
            must("ip", "-n", ns, "link", "set", "lo", "up")
        for part, host in (("a", 2), ("b", 6)):
            ns, end, peer = names[part], f"sb{tag}{part}", f"sb{tag}r{part}"
            must("ip", "link", "add", end, "netns", ns, "type", "veth",
                 "peer", "name", peer, "netns", names["r"])
            must("ip", "-n", names["r"], "addr", "add", f"{subnet}.{host - 1}/30", "dev", peer)
            must("ip", "-n", ns, "addr", "add", f"{subnet}.{host}/30", "dev", end)
            must("ip", "-n", names["r"], "link", "set", peer, "up")
            must("ip", "-n", ns, "link", "set", end, "up")
        rules = subprocess.run(["ip", "netns", "exec", names["a"], "nft", "-f", "-"],
                               input=loss_ruleset(f"sb{tag}a", LOSS_PERCENT),
                               capture_output=True, text=True, timeout=30, check=False)
        if rules.returncode != 0:
            pytest.skip(f"nftables rules are not available here: {rules.stderr.strip()}")
        yield Hosts(names["r"], names["a"], names["b"], f"sb{tag}a", f"{subnet}.1",
                    f"{subnet}.5")
    finally:
        for ns in created:
            for pid in run("ip", "netns", "pids", ns).stdout.split():
                os.kill(int(pid), signal.SIGKILL)  # only this test's processes live there
            run("ip", "netns", "del", ns)


def test_parts_in_their_own_namespaces_fly_as_one_flock_through_a_lossy_link(
        tmp_path: Path, hosts: Hosts) -> None:
    parts = make_parts(tmp_path, hosts.exec_in(hosts.a), hosts.exec_in(hosts.b))
    procs: list[Process] = []
    try:
        routers, _ = fly_joined_swarm(
            procs, parts,
            routers=[[*hosts.exec_in(hosts.router),
                      *swarm_bridge_cmd("router", "--listen", f"tcp/0.0.0.0:{ROUTER_PORT}")]],
            halves_connect=[f"tcp/{hosts.router_a}:{ROUTER_PORT}",
                            f"tcp/{hosts.router_b}:{ROUTER_PORT}"],
            command=[*hosts.exec_in(hosts.router),
                     *swarm_bridge_cmd("command", "start", "--zenoh-connect",
                                       f"tcp/127.0.0.1:{ROUTER_PORT}")],
            duration=DURATION)
        stop_routers(routers)
    finally:
        for proc in procs:
            proc.stop()
    counters = loss_counters(hosts.a)
    print(f"part a's link ({hosts.link_a}): nftables dropped {counters['dropped']} of "
          f"{counters['packets']} packets")
    assert counters["packets"] > 1000
    assert 0.1 < counters["dropped"] / counters["packets"] < 0.3
    check_one_flock(parts)
    for part in parts:
        assert processes_mentioning(str(part.out)) == []
