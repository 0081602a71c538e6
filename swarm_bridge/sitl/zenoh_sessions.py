"""The Zenoh sessions of a SITL run built from the user's ``[zenoh]`` options.

``swarm-bridge sitl`` takes the Zenoh options of every command that joins a swarm
(``--swarm``, ``--zenoh-config``, ``--zenoh-listen``, ``--zenoh-connect``; DESIGN
section 6). What they mean for a run:

- **Own router** (no ``--join``): the recorder's session is the swarm's embedded router.
  Its base is the json5 file ``zenoh.config`` (transport settings, TLS, whatever the user
  keeps there; the file may leave the mode unset or say ``router``); it listens on a free
  loopback port, for the workers, plus the file's own listen endpoints and every
  ``zenoh.listen``, so that ``monitor`` and ``command`` elsewhere can reach the swarm; it
  connects to every ``zenoh.connect`` (another router: the local swarm joins the user's
  Zenoh network). The workers are clients of the loopback port with no file: that link
  is the run's own wiring.
- **Joined run** (``--join EP``): the recorder and the workers are clients of EP, each on
  the file as base (a TLS client config, for instance; its mode unset or ``client``).
  ``zenoh.listen`` and a ``zenoh.connect`` other than EP are refused: EP is the one
  endpoint.
- **Secure run** (``--secure``): the run makes its own keys and configs, so a
  ``zenoh.config`` is refused.
"""

from __future__ import annotations

import json

import msgspec
import zenoh

from swarm_bridge.config import Config
from swarm_bridge.errors import ConfigError
from swarm_bridge.share.params import ZenohConfig


def file_mode_and_listen(path: str) -> tuple[str | None, tuple[str, ...]]:
    """The mode (None if unset) and the router's listen endpoints of a Zenoh json5 file.

    Raises :class:`ConfigError` if Zenoh cannot read it.
    """
    try:
        conf = zenoh.Config.from_file(path)
        mode = json.loads(conf.get_json("mode"))
        listen = json.loads(conf.get_json("listen/endpoints"))
    except (zenoh.ZError, ValueError) as exc:
        raise ConfigError(path, "zenoh.config", "a Zenoh json5 config file", str(exc)) from None
    if isinstance(listen, dict):  # per-mode endpoints
        listen = listen.get("router", [])
    return mode, tuple(str(ep) for ep in listen or [])


def check_run_zenoh(config: Config, *, secure: bool, source: str) -> None:
    """Refuse Zenoh options a run cannot honour (see the module docstring); ``source``
    names where they came from in the message."""
    zcfg, join = config.zenoh, config.sitl.join
    if secure and zcfg.config:
        raise ConfigError(source, "zenoh.config", "no Zenoh config file with --secure (the "
                          "run makes its own in OUT/keys)", zcfg.config)
    if join and zcfg.listen:
        raise ConfigError(source, "zenoh.listen", f"no listen endpoint in a joined run (its "
                          f"sessions are clients of {join})", list(zcfg.listen))
    if join and set(zcfg.connect) - {join}:
        raise ConfigError(source, "zenoh.connect", f"no endpoint but {join} in a joined run "
                          "(its sessions are clients of the --join endpoint)",
                          list(zcfg.connect))
    if not zcfg.config or secure:
        return
    mode, _ = file_mode_and_listen(zcfg.config)
    allowed = ("client",) if join else ("router",)
    if mode is not None and mode not in allowed:
        role = (f"the clients of {join}" if join else "the run's embedded router")
        raise ConfigError(zcfg.config, "mode", f"no mode or {allowed[0]!r} ({role})", mode)


def router_session_config(zcfg: ZenohConfig, loopback: str) -> ZenohConfig:
    """The embedded router: listening on ``loopback`` (the workers' endpoint), the file's
    listen endpoints and ``zcfg.listen``; connecting to ``zcfg.connect``."""
    own = file_mode_and_listen(zcfg.config)[1] if zcfg.config else ()
    listen = tuple(dict.fromkeys((loopback, *own, *zcfg.listen)))
    return msgspec.structs.replace(zcfg, mode="router", listen=listen,
                                   multicast_scouting=False)


def client_session_config(zcfg: ZenohConfig, router: str) -> ZenohConfig:
    """A client of ``router`` on the file as base (a joined run's recorder)."""
    return msgspec.structs.replace(zcfg, mode="client", connect=(router,), listen=(),
                                   multicast_scouting=False)
