"""The flock agent: lifecycle and control loop of one vehicle (see :mod:`.agent`)."""

from swarm_bridge.agent.agent import (
    Agent,
    AgentPhase,
    AgentStats,
    run_agents,
    shutdown_agents,
)

__all__ = ["Agent", "AgentPhase", "AgentStats", "run_agents", "shutdown_agents"]
