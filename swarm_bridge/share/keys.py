"""Zenoh key expressions of a swarm (DESIGN section 3), with the default prefix ``swarm``:

- ``swarm/<swarm>/state/<sysid>``: an agent's :class:`~.codec.StateRecord`, every tick;
- ``swarm/<swarm>/alive/<sysid>``: its liveliness token;
- ``swarm/<swarm>/command``: swarm commands (:class:`~.command.SwarmCommand`);
- ``swarm/<swarm>/cell/<ix>/<iy>/<sysid>``: the same state under its spatial cell
  (:mod:`.cells`, with ``share.cells``), ``ix``, ``iy`` signed integers.

``prefix`` may have several segments (``lab/swarm``); ``swarm`` is one segment.
"""

from __future__ import annotations

_FORBIDDEN = frozenset("*$?#")


def _check_prefix(prefix: str) -> None:
    segments = prefix.split("/")
    if not prefix or any(not s or _FORBIDDEN & set(s) for s in segments):
        raise ValueError(f"bad key prefix {prefix!r}: segments without * $ ? #, none empty")


def _check_swarm(swarm: str) -> None:
    if not swarm or "/" in swarm or _FORBIDDEN & set(swarm):
        raise ValueError(f"bad swarm id {swarm!r}: one key segment without / * $ ? #")


def _check_sysid(sysid: int) -> None:
    if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255:
        raise ValueError(f"sysid must be an integer 1..255, got {sysid!r}")


def swarm_root(prefix: str, swarm: str) -> str:
    """``PREFIX/<swarm>``."""
    _check_prefix(prefix)
    _check_swarm(swarm)
    return f"{prefix}/{swarm}"


def state_key(prefix: str, swarm: str, sysid: int) -> str:
    """``PREFIX/<swarm>/state/<sysid>``."""
    _check_sysid(sysid)
    return f"{swarm_root(prefix, swarm)}/state/{sysid}"


def alive_key(prefix: str, swarm: str, sysid: int) -> str:
    """``PREFIX/<swarm>/alive/<sysid>``."""
    _check_sysid(sysid)
    return f"{swarm_root(prefix, swarm)}/alive/{sysid}"


def command_key(prefix: str, swarm: str) -> str:
    """``PREFIX/<swarm>/command``."""
    return f"{swarm_root(prefix, swarm)}/command"


def cell_key(prefix: str, swarm: str, cell: tuple[int, int], sysid: int) -> str:
    """``PREFIX/<swarm>/cell/<ix>/<iy>/<sysid>``."""
    _check_sysid(sysid)
    return f"{_cell_root(prefix, swarm, cell)}/{sysid}"


def cell_wildcard(prefix: str, swarm: str, cell: tuple[int, int]) -> str:
    """``PREFIX/<swarm>/cell/<ix>/<iy>/*``: every state published in one cell."""
    return f"{_cell_root(prefix, swarm, cell)}/*"


def _cell_root(prefix: str, swarm: str, cell: tuple[int, int]) -> str:
    if len(cell) != 2 or any(isinstance(i, bool) or not isinstance(i, int) for i in cell):
        raise ValueError(f"a cell index is two integers (ix, iy), got {cell!r}")
    return f"{swarm_root(prefix, swarm)}/cell/{cell[0]}/{cell[1]}"


def state_wildcard(prefix: str, swarm: str) -> str:
    """``PREFIX/<swarm>/state/*``: every member's state."""
    return f"{swarm_root(prefix, swarm)}/state/*"


def alive_wildcard(prefix: str, swarm: str) -> str:
    """``PREFIX/<swarm>/alive/*``: every member's liveliness token."""
    return f"{swarm_root(prefix, swarm)}/alive/*"


def sysid_from_key(key: str) -> int:
    """The sysid in the last segment of a state or alive key.

    Raises
    ------
    ValueError
        If the last segment is not a decimal integer 1..255 (``"7"``, not ``"07"``, ``"+7"``
        or ``"x"``).
    """
    last = key.rpartition("/")[2]
    if not (last.isascii() and last.isdigit()) or (len(last) > 1 and last[0] == "0"):
        raise ValueError(f"key {key!r} does not end in a numeric sysid")
    sysid = int(last)
    if not 1 <= sysid <= 255:
        raise ValueError(f"key {key!r}: sysid {sysid} outside 1..255")
    return sysid
