"""The mTLS Zenoh swarm of ``swarm-bridge keys init`` on 127.0.0.1: the router's access
control delivers what each identity may send and drops the rest; a foreign CA cannot join;
``router``, ``command``, ``monitor`` and ``agent`` all work on their ``--zenoh-config`` file.

Counts (printed with ``-s``): the test sends impostor states and agent commands and checks
that none arrives, while every genuine one does.
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time

import pytest
import zenoh
from agent_support import ORIGIN, fleet
from share_util import free_port, record, subprocess_env, swarm_bridge_cmd, wait_until

from swarm_bridge.config import ZenohConfig
from swarm_bridge.keys.init import init_keys, parse_tls_endpoint
from swarm_bridge.share.bus import SwarmBus
from swarm_bridge.share.codec import StatusFlags, encode_state
from swarm_bridge.share.session import ZenohOpenError, open_session

pytestmark = pytest.mark.protocol
SWARM = "sec"
N = 20


class Counter:
    """Samples received per key (a Zenoh subscriber callback: only counts)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.by_key: dict[str, int] = {}

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.lock:
            key = str(sample.key_expr)
            self.by_key[key] = self.by_key.get(key, 0) + 1

    def get(self, key: str) -> int:
        with self.lock:
            return self.by_key.get(key, 0)


@pytest.fixture
def secure(tmp_path):
    """Keys for agents 1-3 and one operator, and ``swarm-bridge router`` running on them."""
    port = free_port()
    keys = init_keys(tmp_path / "keys", swarm=SWARM, agents=[1, 2, 3], operators=1,
                     router=parse_tls_endpoint(f"tls/127.0.0.1:{port}"))
    proc = subprocess.Popen(swarm_bridge_cmd("router", "--zenoh-config", str(keys.router)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=subprocess_env())
    try:
        assert proc.stdout is not None
        ready = proc.stdout.readline()
        assert ready.startswith("swarm-bridge router: ready"), ready + proc.stderr.read()
        assert f"tls/127.0.0.1:{port}" in ready
        yield keys
    finally:
        proc.terminate()
        proc.communicate(timeout=20)


def _session(path) -> zenoh.Session:
    return open_session(ZenohConfig(config=str(path)))


def test_states_and_tokens_only_under_ones_own_sysid(secure):
    with _session(secure.operators[1]) as watch, _session(secure.agents[1]) as a1, \
            _session(secure.agents[2]) as a2, SwarmBus(watch, SWARM) as bus:
        counter = Counter()
        watch.declare_subscriber(f"swarm/{SWARM}/state/*", counter)
        own = a1.declare_publisher(f"swarm/{SWARM}/state/1")
        forged = a1.declare_publisher(f"swarm/{SWARM}/state/2")  # agent 1 posing as 2
        wait_until(lambda: own.matching_status.matching, 10.0)
        token = a1.liveliness().declare_token(f"swarm/{SWARM}/alive/1")
        fake_token = a1.liveliness().declare_token(f"swarm/{SWARM}/alive/3")
        for seq in range(N):
            own.put(encode_state(record(sysid=1, seq=seq)))
            forged.put(encode_state(record(sysid=2, seq=seq)))
            time.sleep(0.01)
        wait_until(lambda: counter.get(f"swarm/{SWARM}/state/1") == N, 10.0)
        wait_until(lambda: 1 in bus.members(), 10.0)
        # agent 2's own states and token still arrive: the impostor did not displace it
        real = a2.declare_publisher(f"swarm/{SWARM}/state/2")
        token2 = a2.liveliness().declare_token(f"swarm/{SWARM}/alive/2")
        wait_until(lambda: real.matching_status.matching, 10.0)
        for seq in range(N):
            real.put(encode_state(record(sysid=2, seq=100 + seq)))
            time.sleep(0.01)
        wait_until(lambda: counter.get(f"swarm/{SWARM}/state/2") == N, 10.0)
        wait_until(lambda: {1, 2} <= bus.members(), 10.0)
        time.sleep(0.5)   # time for anything late (the blocked puts) to show up
        assert counter.get(f"swarm/{SWARM}/state/2") == N   # only agent 2's own
        assert bus.latest()[2].record.seq >= 100
        assert 3 not in bus.members()
        print(f"\nimpostor states blocked: {N} of {N} (and 1 of 1 foreign liveliness token); "
              f"genuine delivered: {counter.get(f'swarm/{SWARM}/state/1')} + "
              f"{counter.get(f'swarm/{SWARM}/state/2')} of {2 * N}")
        for obj in (token, fake_token, token2, own, forged, real):
            obj.undeclare()


def test_only_operators_command(secure):
    key = f"swarm/{SWARM}/command"
    with _session(secure.agents[1]) as listener, SwarmBus(listener, SWARM) as bus:
        counter = Counter()
        listener.declare_subscriber(key, counter)
        agent = subprocess.run(
            swarm_bridge_cmd("command", "land", "--swarm", SWARM, "--zenoh-config",
                             str(secure.agents[2]), "--repeat", str(N), "--interval", "0.01"),
            capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)
        assert agent.returncode == 0, agent.stderr   # it matched a subscriber, but ...
        time.sleep(0.5)
        assert counter.get(key) == 0 and bus.stats.commands == 0   # ... nothing arrived
        operator = subprocess.run(
            swarm_bridge_cmd("command", "hold", "--swarm", SWARM, "--zenoh-config",
                             str(secure.operators[1]), "--repeat", str(N), "--interval",
                             "0.01"),
            capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)
        assert operator.returncode == 0, operator.stderr
        wait_until(lambda: counter.get(key) == N, 10.0)
        cmds, _ = bus.commands_since(0)
        assert [c.kind for c in cmds] == ["hold"]
        print(f"\nagent commands blocked: {N} of {N}; operator commands delivered: "
              f"{counter.get(key)} of {N}")


def test_monitor_sees_the_swarm_through_its_operator_file(secure):
    with _session(secure.agents[3]) as a3, SwarmBus(a3, SWARM) as bus:
        member = bus.member(3)
        stop = threading.Event()

        def publish() -> None:
            seq = 0
            while not stop.is_set():
                member.publish(record(sysid=3, seq=seq))
                seq += 1
                stop.wait(0.05)

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        try:
            proc = subprocess.run(
                swarm_bridge_cmd("monitor", "--json", "--swarm", SWARM, "--zenoh-config",
                                 str(secure.operators[1]), "--count", "3", "--duration", "30"),
                capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)
        finally:
            stop.set()
            thread.join(timeout=5)
            member.close()
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count('"sysid": 3') == 3


def test_a_certificate_from_another_ca_cannot_connect(secure, tmp_path):
    endpoint = secure.router.read_text().split('"endpoints": [\n')[1].split('"')[1]
    other = init_keys(tmp_path / "other", swarm=SWARM, agents=[1], operators=0,
                      router=parse_tls_endpoint(endpoint))
    with pytest.raises(ZenohOpenError) as info:
        _session(other.agents[1]).close()
    message = str(info.value)
    assert endpoint in message and str(other.agents[1]) in message
    proc = subprocess.run(
        swarm_bridge_cmd("monitor", "--json", "--swarm", SWARM, "--zenoh-config",
                         str(other.agents[1]), "--duration", "5"),
        capture_output=True, text=True, timeout=60, env=subprocess_env(), check=False)
    assert proc.returncode == 1
    assert endpoint in proc.stderr and str(other.agents[1]) in proc.stderr


def test_agent_command_flies_signed_on_its_own_files(secure, tmp_path):
    """``swarm-bridge agent --zenoh-config agent-1.json5 --signing-key mavlink-1.key`` next
    to a signing vehicle: airborne, its state seen by an operator through the router."""
    cfg = tmp_path / "agent.toml"
    cfg.write_text(f"[swarm]\nid = \"{SWARM}\"\norigin = [{ORIGIN[0]}, {ORIGIN[1]}, "
                   f"{ORIGIN[2]}]\naltitude = 5.0\n\n[agent]\nstart = \"command\"\n"
                   "command_timeout = 0.5\n")
    key = secure.mavlink[1]
    with fleet("px4", signing_key=str(key)) as sim, _session(secure.operators[1]) as watch, \
            SwarmBus(watch, SWARM) as bus:
        child = subprocess.Popen(
            swarm_bridge_cmd("agent", "--config", str(cfg), "--mavlink",
                             f"udpout:127.0.0.1:{sim.port(0)}", "--zenoh-config",
                             str(secure.agents[1]), "--signing-key", str(key), "--status", "0"),
            env=subprocess_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            def airborne() -> bool:
                held = bus.latest().get(1)
                return held is not None and bool(held.record.flags & StatusFlags.AIRBORNE)

            wait_until(airborne, 90.0)
            v = sim.vehicles[0]
            assert v.stats.rx_unsigned_rejected == 0 and v.stats.rx_bad_signature == 0
            assert sim.call(lambda: len(v.signing.state.stream_timestamps)) >= 1
        finally:
            child.send_signal(signal.SIGINT)
            try:
                _, err = child.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                child.kill()
                _, err = child.communicate()
        assert child.returncode == 0, err[-3000:]
