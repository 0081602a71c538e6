"""The flock agent: lifecycle and control loop of one vehicle.

Modules: :mod:`.agent` (:class:`~.agent.Agent`), :mod:`.phases` (the phase transition
table), :mod:`.take_control` (per autopilot), :mod:`.schedule`, :mod:`.tick`,
:mod:`.control` (the per-tick command), :mod:`.publish`, :mod:`.impostor`, :mod:`.pilot`,
:mod:`.exit`, :mod:`.host` (``run_agents``, ``shutdown_agents``), :mod:`.stats`,
:mod:`.logs` and :mod:`.params` (the ``[agent]`` section). This file imports none of
them, so that the config loader reads the section without loading the agent (which
itself reads the assembled config).
"""
