"""A fake swarm bus for unit tests: states and commands in lists, no Zenoh."""

from __future__ import annotations

import time

from swarm_bridge.share.bus import Received
from swarm_bridge.share.codec import CentroidRecord, StateRecord
from swarm_bridge.share.command import SwarmCommand
from swarm_bridge.share.neighbours import StateTable


class FakeMember:
    def __init__(self, bus: FakeBus, sysid: int) -> None:
        self.bus, self.sysid, self.closed = bus, sysid, False

    def publish(self, record: StateRecord, centroid: CentroidRecord | None = None) -> None:
        self.bus.published.append(record)
        self.bus.centroids.append(centroid)
        if self.bus.echo:  # as a Zenoh session delivers its own puts to its subscription
            self.bus.records[self.sysid] = Received(record, time.time(), centroid)

    def close(self) -> None:
        self.closed = True


class FakeBus:
    """``records`` are the states others publish; ``published`` what the agents put, and
    ``centroids`` the centroid records attached (None: none); with ``echo``, what the
    agents put is also their record at once."""

    swarm = "unit"

    def __init__(self, echo: bool = False) -> None:
        self.echo = echo
        self.records: dict[int, Received] = {}
        self.published: list[StateRecord] = []
        self.centroids: list[CentroidRecord | None] = []
        self.commands: list[SwarmCommand] = []

    def command_cursor(self) -> int:
        return len(self.commands)

    def commands_since(self, cursor: int) -> tuple[list[SwarmCommand], int]:
        return self.commands[cursor:], len(self.commands)

    def latest(self) -> dict[int, Received]:
        return dict(self.records)

    def table(self) -> StateTable:
        return StateTable.of(self.records)

    def state(self, sysid: int, *, fresh: bool = True) -> Received | None:
        return self.records.get(sysid)

    def member(self, sysid: int) -> FakeMember:
        return FakeMember(self, sysid)

    def send(self, kind: str, target: tuple[float, float] | None = None) -> None:
        self.commands.append(SwarmCommand(kind, target, len(self.commands), time.time()))
