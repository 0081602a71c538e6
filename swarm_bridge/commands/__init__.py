"""Sub-commands of ``swarm-bridge``; each module has ``register(subparsers)``."""
