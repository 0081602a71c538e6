"""Share: the swarm's state, membership and commands over Zenoh (DESIGN section 3).

- :mod:`.codec`: the fixed binary state record and its strict decoder, and the optional
  agreed-centroid record attached to a state.
- :mod:`.keys`: key expressions ``PREFIX/<swarm>/state/<sysid>``, ``.../alive/<sysid>``,
  ``.../command`` and their parsers.
- :mod:`.command`: the swarm command record (start, hold, land, goto).
- :mod:`.params`: the ``[zenoh]`` and ``[share]`` config sections and the endpoint grammar.
- :mod:`.session`: a Zenoh session from that section.
- :mod:`.bus`: :class:`~.bus.SwarmBus`, one session's subscriptions shared by every agent
  that a process hosts, and :class:`~.bus.Member`, one agent's token and publisher.
- :mod:`.cells`: spatial cell keys (``share.cells``): the cell geometry with hysteresis,
  a member's cell publisher, a bus's subscriptions to the cells in sight.
- :mod:`.neighbours`: :class:`~.neighbours.NeighbourTable`, pure logic turning the bus's
  latest states into the control law's neighbour array.

All positions are ENU metres in the swarm frame, velocities ENU m/s, times UNIX seconds.
"""
