"""Benchmarks behind ``swarm-bridge bench``; one module per kind, each with ``register``."""
