"""The ``swarm-bridge`` dispatcher imports the module of the command being run, no other."""

from __future__ import annotations

import subprocess
import sys

import pytest

from swarm_bridge.cli import COMMANDS, build_parser, chosen_command


def summaries(parser) -> dict[str, str]:
    """Each sub-command's summary line as the top-level parser lists it."""
    sub = next(a for a in parser._actions if a.dest == "command")
    return {action.dest: action.help for action in sub._choices_actions}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_summary_lines_are_the_command_modules_own(name: str) -> None:
    # the table lists a command without importing it; its module's parser says the same
    assert summaries(build_parser(name))[name] == COMMANDS[name]
    assert summaries(build_parser(None)) == COMMANDS


def test_the_command_is_the_first_argument_that_is_not_an_option() -> None:
    assert chosen_command(["sim", "--config", "x.toml"]) == "sim"
    assert chosen_command(["--version"]) is None
    assert chosen_command(["no-such-command"]) is None
    assert chosen_command([]) is None


LOADED = """
import sys
from swarm_bridge.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
print("loaded:" + ",".join(sorted(m for m in sys.modules
                      if m.startswith("swarm_bridge.commands.") or m.split(".")[0] in
                      ("matplotlib", "zenoh", "control", "vehicle_sim", "rerun", "pymavlink"))))
"""


@pytest.mark.protocol
@pytest.mark.parametrize(("argv", "expected"), [
    (["--help"], set()),
    # matplotlib is imported by sim's figure process, not by the command's module
    (["sim", "--help"], {"swarm_bridge.commands.sim", "swarm_bridge.commands.run_options"}),
    (["router", "--help"], {"swarm_bridge.commands.router", "swarm_bridge.commands.common",
                            "zenoh"}),
])
def test_only_the_chosen_commands_modules_are_imported(argv: list[str],
                                                        expected: set[str]) -> None:
    done = subprocess.run([sys.executable, "-c", LOADED.format(argv=argv)],
                          capture_output=True, text=True, timeout=120, check=True)
    line = done.stdout.strip().splitlines()[-1]
    assert line.startswith("loaded:")
    loaded = set(filter(None, line.removeprefix("loaded:").split(",")))
    tops = {m if m.startswith("swarm_bridge.") else m.split(".")[0] for m in loaded}
    assert tops == expected
