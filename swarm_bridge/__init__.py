"""swarm-bridge: LQR flocking agents that fly MAVLink vehicles and share state over Zenoh.

Frames: the swarm frame is ENU metres around the swarm origin; MAVLink setpoints are NED.
"""

__version__ = "0.1.0"
