"""``swarm-bridge sitl``: the wiring that flies a whole simulated swarm on one machine.

It starts the vehicles (``vehicle-sim`` as a subprocess), an embedded Zenoh router on
loopback, worker processes that each host several flock agents sharing one Zenoh session,
and a recorder. It imports neither the vehicles' code nor any agent internals beyond the
agent's public class: the agents see a MAVLink connection string, as on a real vehicle.
"""
