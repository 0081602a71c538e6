"""The flock agent: lifecycle and control loop of one vehicle.

Modules: :mod:`.agent` (:class:`~.agent.Agent`, ``run_agents``, ``shutdown_agents``),
:mod:`.control` (the per-tick command) and :mod:`.params` (the ``[agent]`` section). This
file imports none of them, so that the config loader reads the section without loading the
agent (which itself reads the assembled config).
"""
