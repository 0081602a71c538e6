"""The README's recipes as data: its sections, code blocks and inline commands, turned
into argv lists with only the substitutions the README names (hosts, ports, hardware)."""

from __future__ import annotations

import re
import shlex
import sys
from collections.abc import Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PROGRAMS = {"swarm-bridge": "swarm_bridge", "vehicle-sim": "vehicle_sim"}
"""The README's console scripts and the modules they run (``python -m``, this interpreter)."""


def section(title: str, text: str | None = None) -> str:
    """The README's section headed ``title`` (any level), up to the next heading of the
    same or a higher level."""
    text = README.read_text() if text is None else text
    match = re.search(rf"^(#+) {re.escape(title)}\n", text, re.M)
    assert match is not None, f"no section {title!r} in the README"
    level = len(match.group(1))
    rest = text[match.end():]
    end = re.search(rf"^#{{1,{level}}} ", rest, re.M)
    return rest[:end.start()] if end else rest


def code_blocks(text: str, lang: str) -> list[str]:
    """The fenced ``lang`` blocks of ``text`` (indented ones too), dedented."""
    blocks = []
    for indent, body in re.findall(rf"^( *)```{lang}\n(.*?)^\1```", text, re.M | re.S):
        blocks.append("".join(line[len(indent):] + "\n" for line in body.splitlines()))
    return blocks


def block_commands(block: str) -> list[str]:
    """The command lines of a shell block: continuations joined, comments dropped."""
    joined = re.sub(r"\\\n\s*", " ", block)
    lines = (line.split(" #", 1)[0].strip() for line in joined.splitlines())
    return [line for line in lines if line and not line.startswith("#")]


def inline_commands(text: str) -> list[str]:
    """The inline code spans of ``text`` that run one of the README's programs, in order,
    with the line breaks of the markdown source folded to spaces."""
    spans = (" ".join(span.split()) for span in re.findall(r"`([^`]+)`", text))
    return [span for span in spans if span.split(" ", 1)[0] in PROGRAMS]


def substitute(command: str, replace: Mapping[str, str]) -> str:
    """``command`` with each whole token part in ``replace`` swapped (hosts, ports, device
    strings): a match must not continue a number or a dotted address on either side."""
    for old, new in replace.items():
        command = re.sub(rf"(?<![\w.]){re.escape(old)}(?![\w])", new, command)
    return command


def argv(command: str) -> list[str]:
    """The argv of a README command line, its program run as ``python -m`` here."""
    words = shlex.split(command)
    assert words[0] in PROGRAMS, f"not one of the README's programs: {command!r}"
    return [sys.executable, "-m", PROGRAMS[words[0]], *words[1:]]


def numbered_steps(text: str) -> list[str]:
    """The items of the numbered lists (``1. ...``) of ``text``, in order."""
    return [m.group(1) for m in re.finditer(r"^\d+\. (.*?)(?=^\d+\. |^\S|\Z)", text,
                                            re.M | re.S)]
