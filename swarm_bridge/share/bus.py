"""The swarm bus: one Zenoh session's subscriptions, shared by every agent a process hosts.

DESIGN section 3: N agents in one process that each held their own subscription would
cost N^2 deliveries per tick; a :class:`SwarmBus` subscribes once to
``PREFIX/<swarm>/state/*``, ``PREFIX/<swarm>/alive/*`` (with history, so members that
joined earlier are known) and ``PREFIX/<swarm>/command``, and every hosted agent reads
what it received. Agents still learn about each other only through Zenoh: a hosted
agent's own publications come back through the same session like anyone else's.

State samples, the traffic that grows with the swarm (N x 20 Hz), are not handed to a
Python callback: Zenoh queues them in a ring channel (:data:`STATE_RING` samples, the
oldest dropped when full) and every reader (:meth:`SwarmBus.latest`, :meth:`SwarmBus.state`,
:attr:`SwarmBus.stats`) first drains it in its own thread, decoding and storing under the
lock. So a process's control loop holds the GIL without a Zenoh thread waking for every
sample of every member. The rare liveliness and command samples keep callbacks, which
only decode and store under the lock (STYLE.md: no work, no Zenoh calls inside
callbacks). Rejected state samples are counted by reason in :attr:`SwarmBus.stats` and
never reach :meth:`SwarmBus.latest`.

With a :class:`~.cells.CellGrid` (``share.cells``), the state subscription is the cells
the hosted members can see (:class:`~.cells.CellSubscriptions`, updated as each member
publishes) instead of ``state/*``, and each member publishes under its cell key as well
as its state key; membership (the tokens) and commands are the whole swarm's either way.

Membership is the liveliness token: a sysid is in :meth:`SwarmBus.latest` only while its
token ``PREFIX/<swarm>/alive/<sysid>`` is alive, and it is removed the moment Zenoh
reports the token gone (undeclared, session closed, process killed so the TCP link
closes, or the link lease expired for a silent peer: ``zenoh.lease``). Zenoh aggregates
tokens by key: the token is gone when the last session holding it is gone.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from types import TracebackType

import msgspec
import zenoh

from swarm_bridge.share.cells import CellGrid, CellPublisher, CellSubscriptions
from swarm_bridge.share.codec import (
    CentroidDecodeError,
    CentroidRecord,
    StateDecodeError,
    StateRecord,
    decode_centroid,
    decode_state,
    encode_centroid,
    encode_state,
)
from swarm_bridge.share.command import (
    CommandDecodeError,
    SwarmCommand,
    decode_command,
    encode_command,
)
from swarm_bridge.share.keys import (
    alive_key,
    alive_wildcard,
    command_key,
    state_key,
    state_wildcard,
    sysid_from_key,
)
from swarm_bridge.share.neighbours import StateTable

_PUT = zenoh.SampleKind.PUT
COMMAND_HISTORY = 1024
"""Commands a bus keeps for :meth:`SwarmBus.commands_since`; older ones are forgotten."""
STATE_RING = 16384
"""State samples Zenoh keeps for the next read of the bus (about 3 s of a 250-member swarm
at 20 Hz); older ones are dropped unseen."""


class Received(msgspec.Struct, frozen=True):
    """A valid state record and when it arrived (a frozen struct, as the records).

    Attributes
    ----------
    record: the decoded :class:`~swarm_bridge.share.codec.StateRecord`.
    received: s, UNIX epoch (``time.time()``) when the sample was taken from Zenoh's queue
        by a read of the bus (within a control period of its arrival).
    centroid: the valid agreed-centroid record attached to it, or None (none attached, an
        older peer, or refused: counted in :attr:`ShareStats.centroids_rejected`).
    """

    record: StateRecord
    received: float
    centroid: CentroidRecord | None = None


@dataclass(frozen=True)
class ShareStats:
    """Counters of a :class:`SwarmBus` (a snapshot).

    Attributes
    ----------
    received: state samples that arrived (accepted + every rejected one).
    accepted: state samples stored as a member's latest state.
    rejected: state samples refused, by reason: the decoder's ("length", "version",
        "sysid", "non_finite", "implausible", "mode"), "key" (no numeric sysid in the key),
        "stale" (not newer than the held state), "delete" (a DELETE sample on a state key),
        "error" (an unexpected exception, a bug).
    joins: liveliness tokens that appeared (including those reported by history).
    leaves: liveliness tokens that disappeared.
    commands: distinct commands received (repeats of one payload count once).
    commands_rejected: command samples refused, by reason.
    centroids: agreed-centroid records accepted with an accepted state.
    centroids_rejected: agreed-centroid records refused, by the decoder's reason
        ("length", "version", "seq", "non_finite", "implausible"); their states are kept
        (the member is left out of the consensus only).
    """

    received: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    joins: int = 0
    leaves: int = 0
    commands: int = 0
    commands_rejected: dict[str, int] = field(default_factory=dict)
    centroids: int = 0
    centroids_rejected: dict[str, int] = field(default_factory=dict)


class _Counters:
    """Mutable counters, guarded by the bus lock."""

    def __init__(self) -> None:
        self.received = 0
        self.accepted = 0
        self.rejected: dict[str, int] = {}
        self.joins = 0
        self.leaves = 0
        self.commands = 0
        self.commands_rejected: dict[str, int] = {}
        self.centroids = 0
        self.centroids_rejected: dict[str, int] = {}

    def snapshot(self) -> ShareStats:
        return ShareStats(self.received, self.accepted, dict(self.rejected), self.joins,
                          self.leaves, self.commands, dict(self.commands_rejected),
                          self.centroids, dict(self.centroids_rejected))


def _is_newer(new: StateRecord, held: StateRecord) -> bool:
    """Whether ``new`` supersedes ``held`` (same sysid).

    Newer means a later sequence number (uint32 serial arithmetic, so the wrap is fine) or,
    for a publisher that restarted from seq 0 while its old token was still alive, a later
    measurement time. A repeat or a reordered older sample is neither.
    """
    diff = (new.seq - held.seq) & 0xFFFFFFFF
    return (0 < diff < 0x80000000) or new.time > held.time


class SwarmBus:
    """One Zenoh session's subscriptions, shared by every agent a process hosts (DESIGN section 3).

    Parameters
    ----------
    session:
        An open Zenoh session; the bus does not close it.
    swarm:
        The swarm id (one key segment).
    prefix:
        First key segment(s), default ``swarm``.
    cells:
        Subscribe to the cells in sight of the hosted members only (None: every state).

    Thread-safe: readers drain the state queue one at a time and store under a lock; every
    reader takes a copy.
    """

    def __init__(self, session: zenoh.Session, swarm: str, prefix: str = "swarm",
                 cells: CellGrid | None = None) -> None:
        self.session = session
        self.cells = cells
        self.swarm = swarm
        self.prefix = prefix
        self._lock = threading.Lock()
        self._drain_lock = threading.Lock()
        self._states: dict[int, Received] = {}
        self._table = StateTable.empty()  # the live members' states, by sysid row
        self._snapshot: StateTable | None = None  # a copy of _table, None once it changed
        self._alive: set[int] = set()
        self._counters = _Counters()
        self._key_sysid: dict[str, int] = {}
        self._commands: list[SwarmCommand] = []
        self._commands_offset = 0
        self._commands_end = 0  # commands ever received: _commands_offset + len(_commands)
        self._seen_commands: deque[bytes] = deque(maxlen=COMMAND_HISTORY)
        self._seen_set: set[bytes] = set()
        self._members: dict[int, Member] = {}
        self._command_seq = itertools.count(int(time.time() * 1000) & 0xFFFFFF)
        self._closed = False
        self._command_key = command_key(prefix, swarm)
        # States and commands first: by the time the liveliness history has answered, the
        # state subscription has (most likely) reached the other sessions as well.
        self._state_subscriber: zenoh.Subscriber | CellSubscriptions = (
            session.declare_subscriber(state_wildcard(prefix, swarm),
                                       zenoh.handlers.RingChannel(STATE_RING))
            if cells is None else CellSubscriptions(session, prefix, swarm, cells, STATE_RING))
        self._subscribers = [
            self._state_subscriber,
            session.declare_subscriber(self._command_key, self._on_command),
            session.liveliness().declare_subscriber(
                alive_wildcard(prefix, swarm), self._on_alive, history=True),
        ]
        self._command_publisher = session.declare_publisher(self._command_key)

    # ----------------------------------------------------------------- Zenoh samples
    def _drain(self) -> None:
        """Decode and store every state sample Zenoh queued since the last read (in the
        caller's thread; one drainer at a time, so samples are stored in arrival order):
        each decoded and checked on its own, then all stored under one hold of the lock,
        their table columns written in one go."""
        with self._drain_lock:
            if self._closed:
                return
            receive = self._state_subscriber.try_recv
            arrived = time.time()
            decoded = []
            while (sample := receive()) is not None:
                got = self._decode(sample, arrived)
                if got is not None:
                    decoded.append(got)
            if decoded:
                self._store(decoded)

    def _decode(self, sample: zenoh.Sample,
                arrived: float) -> tuple[int, Received, str | None] | None:
        """A state sample taken from the queue at UNIX time ``arrived`` (s) as (sysid, what
        is stored, the reason its centroid record was refused or None); None if it is
        refused (counted)."""
        try:
            key = str(sample.key_expr)
            sysid = self._key_sysid.get(key)
            if sysid is None:
                try:
                    sysid = sysid_from_key(key)
                except ValueError:
                    self._reject("key")
                    return None
                self._key_sysid[key] = sysid
            if sample.kind != _PUT:
                self._reject("delete")
                return None
            try:
                record = decode_state(sample.payload.to_bytes(), sysid, now=arrived)
            except StateDecodeError as exc:
                self._reject(exc.reason)
                return None
            attachment = sample.attachment
            centroid, refused = None, None
            if attachment is not None:
                try:
                    centroid = decode_centroid(attachment.to_bytes(), record.seq)
                except CentroidDecodeError as exc:
                    refused = exc.reason
            return sysid, Received(record, arrived, centroid), refused
        except Exception:  # a bug must not kill the reader; it is counted
            self._reject("error")
            return None

    def _store(self, decoded: list[tuple[int, Received, str | None]]) -> None:
        """Store decoded samples in arrival order: each one newer than the state held
        becomes its member's latest; the live members' table columns are written once."""
        with self._lock:
            counters, states, alive = self._counters, self._states, self._alive
            changed: dict[int, Received] = {}
            for sysid, got, refused in decoded:
                counters.received += 1
                held = states.get(sysid)
                if held is not None and not _is_newer(got.record, held.record):
                    counters.rejected["stale"] = counters.rejected.get("stale", 0) + 1
                    continue
                states[sysid] = got
                if sysid in alive:
                    changed[sysid] = got
                counters.accepted += 1
                if got.centroid is not None:
                    counters.centroids += 1
                elif refused is not None:
                    rejected = counters.centroids_rejected
                    rejected[refused] = rejected.get(refused, 0) + 1
            if changed:
                self._table.put_many(changed)
                self._snapshot = None

    def _reject(self, reason: str) -> None:
        with self._lock:
            self._counters.received += 1
            self._counters.rejected[reason] = self._counters.rejected.get(reason, 0) + 1

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            sysid = sysid_from_key(str(sample.key_expr))
            put = sample.kind == zenoh.SampleKind.PUT
        except ValueError:
            return
        except Exception:  # a bug must not kill Zenoh's thread; it is counted
            self._reject("error")
            return
        if not put:
            self._drain()  # a leaver's queued states are stored before it is forgotten
        with self._lock:
            if put:
                if sysid not in self._alive:
                    self._alive.add(sysid)
                    self._counters.joins += 1
                    held = self._states.get(sysid)
                    if held is not None:
                        self._table.put(sysid, held.record.time, held.record.position,
                                        held.record.velocity, held.centroid)
                        self._snapshot = None
            elif sysid in self._alive:
                self._alive.discard(sysid)
                self._states.pop(sysid, None)
                self._table.drop(sysid)
                self._snapshot = None
                self._counters.leaves += 1

    def _on_command(self, sample: zenoh.Sample) -> None:
        try:
            payload = sample.payload.to_bytes()
            cmd = decode_command(payload)
        except Exception as exc:  # CommandDecodeError, or a bug: counted, never raised
            reason = exc.reason if isinstance(exc, CommandDecodeError) else "error"
            with self._lock:
                rejected = self._counters.commands_rejected
                rejected[reason] = rejected.get(reason, 0) + 1
            return
        with self._lock:
            if payload in self._seen_set:
                return
            if len(self._seen_commands) == self._seen_commands.maxlen:
                self._seen_set.discard(self._seen_commands[0])
            self._seen_commands.append(payload)
            self._seen_set.add(payload)
            self._commands.append(cmd)
            self._counters.commands += 1
            if len(self._commands) > COMMAND_HISTORY:
                drop = len(self._commands) - COMMAND_HISTORY
                del self._commands[:drop]
                self._commands_offset += drop
            self._commands_end += 1

    # ------------------------------------------------------------------------- readers
    def latest(self) -> dict[int, Received]:
        """The latest valid state per sysid among members whose liveliness token is alive.

        A copy (cheap: one dict of references); thread-safe.
        """
        self._drain()
        with self._lock:
            return {s: r for s, r in self._states.items() if s in self._alive}

    def table(self) -> StateTable:
        """:meth:`latest` as arrays by sysid row (a snapshot; thread-safe), for
        :meth:`~swarm_bridge.share.neighbours.NeighbourTable.select`. Readers between two
        changes share one snapshot: do not write to it."""
        self._drain()
        with self._lock:
            if self._snapshot is None:
                self._snapshot = self._table.copy()
            return self._snapshot

    def state(self, sysid: int, *, fresh: bool = True) -> Received | None:
        """The latest valid state of one live member, or None (no copy of the table).

        ``fresh=False``: as of the last read of the bus, without draining Zenoh's queue
        first; a check that every hosted agent makes at every tick (its own key's state:
        :class:`~swarm_bridge.agent.impostor.ImpostorWatch`) would otherwise drain and
        store the few samples queued since the previous agent's, once per agent, where
        the batch's table read (:meth:`table`) stores them all once.
        """
        if fresh:
            self._drain()
        with self._lock:
            return self._states.get(sysid) if sysid in self._alive else None

    @property
    def cell_subscriptions(self) -> CellSubscriptions | None:
        """The cell subscriptions (with cells; None: the bus subscribes to every state)."""
        sub = self._state_subscriber
        return sub if isinstance(sub, CellSubscriptions) else None

    def members(self) -> set[int]:
        """Sysids whose liveliness token is alive (with or without a state yet)."""
        with self._lock:
            return set(self._alive)

    def commands_since(self, cursor: int) -> tuple[list[SwarmCommand], int]:
        """Every command received after ``cursor``, and the new cursor.

        Each hosted agent keeps its own cursor; start at 0 for every command this bus has
        received (or :meth:`command_cursor` for only the ones to come). A cursor older than
        the last :data:`COMMAND_HISTORY` commands gets the oldest still held. A cursor
        after every command returns at once, without the lock (every hosted agent asks at
        every step; one int is read atomically, and a command stored meanwhile is the
        next call's).
        """
        if cursor == self._commands_end:
            return [], cursor
        with self._lock:
            end = self._commands_end
            start = max(cursor, self._commands_offset) - self._commands_offset
            return list(self._commands[start:]), end

    def command_cursor(self) -> int:
        """A cursor after every command received so far."""
        with self._lock:
            return self._commands_end

    @property
    def stats(self) -> ShareStats:
        """A snapshot of the counters."""
        self._drain()
        with self._lock:
            return self._counters.snapshot()

    # ------------------------------------------------------------------------- writers
    def member(self, sysid: int) -> Member:
        """Join the swarm as ``sysid``: declare its liveliness token and state publisher."""
        if self._closed:
            raise RuntimeError("SwarmBus is closed")
        if sysid in self._members:
            raise ValueError(f"sysid {sysid} is already a member on this bus")
        member = Member(self, sysid)
        self._members[sysid] = member
        return member

    def send_command(self, kind: str, target: tuple[float, float] | None = None, *,
                     repeats: int = 1, interval: float = 0.05) -> SwarmCommand:
        """Publish a swarm command on ``PREFIX/<swarm>/command``.

        Parameters
        ----------
        kind:
            "start", "hold", "land" or "goto".
        target:
            (x, y), m, swarm ENU frame, for "goto" only.
        repeats:
            Publish the same payload this many times (receivers de-duplicate it), so that a
            subscriber on a lossy link or just joining still gets one.
        interval:
            s between repeats (this call blocks for ``(repeats - 1) * interval``).
        """
        if self._closed:
            raise RuntimeError("SwarmBus is closed")
        if repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {repeats}")
        cmd = SwarmCommand(kind=kind, target=None if target is None else
                           (float(target[0]), float(target[1])),
                           seq=next(self._command_seq) & 0xFFFFFFFF, time=time.time())
        payload = encode_command(cmd)
        for i in range(repeats):
            if i:
                time.sleep(interval)
            self._command_publisher.put(payload)
        return cmd

    def _moved(self, sysid: int, x: float, y: float) -> None:
        """Member ``sysid`` published at ENU ``(x, y)`` m: follow it with the cell
        subscriptions (with cells only)."""
        cells = self.cell_subscriptions
        if cells is not None:
            with self._drain_lock:
                if not self._closed:
                    cells.move(sysid, x, y)

    def _forget(self, sysid: int) -> None:
        self._members.pop(sysid, None)
        cells = self.cell_subscriptions
        if cells is not None:
            with self._drain_lock:
                if not self._closed:
                    cells.forget(sysid)

    def close(self) -> None:
        """Close every member (tokens, publishers) and undeclare the subscriptions."""
        if self._closed:
            return
        with self._drain_lock:
            self._closed = True
        for member in list(self._members.values()):
            member.close()
        for sub in self._subscribers:
            sub.undeclare()
        self._command_publisher.undeclare()

    def __enter__(self) -> SwarmBus:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class Member:
    """One agent on a :class:`SwarmBus`: its liveliness token and its state publisher.

    Created by :meth:`SwarmBus.member`.
    """

    def __init__(self, bus: SwarmBus, sysid: int) -> None:
        self.sysid = sysid
        self._bus = bus
        session = bus.session
        self._publisher = session.declare_publisher(state_key(bus.prefix, bus.swarm, sysid))
        self._token = session.liveliness().declare_token(alive_key(bus.prefix, bus.swarm, sysid))
        self._cell = (None if bus.cells is None else
                      CellPublisher(session, bus.prefix, bus.swarm, sysid, bus.cells))
        self._closed = False

    @property
    def cell(self) -> tuple[int, int] | None:
        """The cell the member's states are published in (None: no cells, or no state yet)."""
        return None if self._cell is None else self._cell.cell

    def publish(self, record: StateRecord, centroid: CentroidRecord | None = None) -> None:
        """Publish ``record`` on ``PREFIX/<swarm>/state/<sysid>`` and, on a bus with cells,
        on its cell key too; its sysid must be ours. A ``centroid`` record (its seq the
        state's) goes as the attachment of the same puts.

        Raises
        ------
        ValueError
            If the record's sysid is not ours, or it does not encode (non-finite, ...).
        RuntimeError
            If the member is closed.
        """
        if self._closed:
            raise RuntimeError(f"member {self.sysid} is closed")
        if record.sysid != self.sysid:
            raise ValueError(f"record sysid {record.sysid} on member {self.sysid}")
        payload = encode_state(record)
        attachment = None
        if centroid is not None:
            if centroid.seq != record.seq:
                raise ValueError(f"centroid record seq {centroid.seq} on state {record.seq}")
            attachment = encode_centroid(centroid)
        if self._cell is not None:  # first: a position without a cell publishes nothing
            x, y = record.position[0], record.position[1]
            self._cell.put(payload, x, y, attachment)
            self._bus._moved(self.sysid, x, y)
        self._publisher.put(payload, attachment=attachment)

    def close(self) -> None:
        """Undeclare the liveliness token (the swarm sees us leave at once) and the publisher."""
        if self._closed:
            return
        self._closed = True
        self._token.undeclare()
        self._publisher.undeclare()
        if self._cell is not None:
            self._cell.undeclare()
        self._bus._forget(self.sysid)

    def __enter__(self) -> Member:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
