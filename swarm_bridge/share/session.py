"""A Zenoh session built from the ``[zenoh]`` config section.

Precedence: the json5 file named by ``zenoh.config`` (if any) is the base; then the
section's values are written over it: ``scouting/multicast/enabled`` and
``transport/link/tx/lease`` always, ``connect/endpoints`` and ``listen/endpoints`` when
they are non-empty, ``mode`` unless the file sets one: the file's mode wins, because the
mTLS client configs of ``swarm-bridge keys init`` only work as clients (a router brokers
between peers only with gossip scouting, which they turn off).

Multicast scouting is off by default: a swarm is wired by explicit endpoints (a router,
or peers that listen and connect), never by whatever answers on the LAN.
"""

from __future__ import annotations

import json

import zenoh

from swarm_bridge.share.params import ZenohConfig


class ZenohOpenError(RuntimeError):
    """Zenoh refused the configuration or could not open the session."""


def zenoh_config(zcfg: ZenohConfig) -> zenoh.Config:
    """The :class:`zenoh.Config` for ``zcfg`` (see the module docstring for precedence).

    Raises
    ------
    ZenohOpenError
        If the json5 file cannot be read or Zenoh rejects a value.
    """
    try:
        conf = zenoh.Config.from_file(zcfg.config) if zcfg.config else zenoh.Config()
        if json.loads(conf.get_json("mode")) is None:
            conf.insert_json5("mode", json.dumps(zcfg.mode))
        if zcfg.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(zcfg.connect)))
        if zcfg.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(zcfg.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(zcfg.multicast_scouting))
        conf.insert_json5("transport/link/tx/lease", json.dumps(round(zcfg.lease * 1000.0)))
    except zenoh.ZError as exc:
        source = f" (file {zcfg.config})" if zcfg.config else ""
        raise ZenohOpenError(f"Zenoh configuration refused{source}: {exc}") from None
    return conf


def open_session(zcfg: ZenohConfig) -> zenoh.Session:
    """Open a Zenoh session for ``zcfg``; the caller closes it (``with`` or ``.close()``).

    Raises
    ------
    ZenohOpenError
        Naming the mode and endpoints, if Zenoh cannot open the session (a listen port in
        use, a client with no reachable router, ...).
    """
    conf = zenoh_config(zcfg)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        mode = json.loads(conf.get_json("mode")) or zcfg.mode
        connect = json.loads(conf.get_json("connect/endpoints"))
        listen = json.loads(conf.get_json("listen/endpoints"))
        source = f", config file {zcfg.config}" if zcfg.config else ""
        hint = (" (a TLS endpoint: check the certificates and CA named in the file, and "
                "that the router trusts the same CA)"
                if any(str(ep).startswith("tls/") for ep in [*_flat(connect), *_flat(listen)])
                else "")
        raise ZenohOpenError(
            f"cannot open a Zenoh {mode} session (connect {_flat(connect)}, "
            f"listen {_flat(listen)}{source}){hint}: {exc}"
        ) from None


def _flat(endpoints: object) -> list[str]:
    """Endpoints as a list, whether Zenoh gave a list or a per-mode dict of lists."""
    if isinstance(endpoints, dict):
        return [str(ep) for eps in endpoints.values() for ep in eps]
    return [str(ep) for ep in endpoints or []]
