"""Shared fixtures of the test suite, and its order and grouping for pytest-xdist.

``make test`` runs the suite on several xdist workers (``--dist loadgroup``). The tests
of a module sharing a module-scoped fixture (a vehicle_sim fleet, a firmware boot) are
put in one ``xdist_group``, one per parameter of that fixture, so that one worker runs
them in turn and each fleet starts once. The real-firmware tests (marker ``firmware``)
are otherwise spread freely: :func:`swarm_bridge.sitl.firmware.claim_instances` gives two
workers booting the same firmware at once different instance numbers, and waits (up to
``INSTANCE_WAIT``) while other workers hold them all.

The protocol tests are collected first, the real-firmware ones among them taking every
other place (so that about half the workers boot firmware at a time, which leaves the
real-time firmware processes their share of a loaded 2-core machine), then the fast unit
tests, so that the long tests start early and the short ones fill the workers at the end
(``make test`` keeps that order: ``--no-loadscope-reorder``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from swarm_bridge.sitl.firmware import INSTANCE_WAIT_ENV

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
WIDE_SCOPES = ("module", "package", "session")
INSTANCE_WAIT = 60.0
"""s a firmware boot may wait for free instance numbers: within the 300-s timeout of a test
whose boot and take-off may take 180 s."""


@pytest.fixture
def configs_dir() -> Path:
    """The shipped ``configs/`` directory."""
    return CONFIGS


def _xdist_group(item: pytest.Item) -> str | None:
    """The item's module and the parameters of its module-wide fixtures, for an item using
    a module-wide fixture of its own module; None for the others."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    wide = [name for name, defs in info.name2fixturedefs.items()
            if any(d.scope in WIDE_SCOPES and d.baseid for d in defs)]
    if not wide:
        return None
    callspec = getattr(item, "callspec", None)
    params = callspec.params if callspec is not None else {}
    group = item.nodeid.split("::", 1)[0]
    # no "]" in a group name: xdist reads "...]@group]" as a parametrized id without a group
    return group + "".join(f":{params[name]}".replace("]", ")")
                           for name in sorted(wide) if name in params)


def pytest_configure(config: pytest.Config) -> None:
    """Let a firmware boot wait for instance numbers that other workers hold (PX4 has ten);
    the variable reaches the ``swarm-bridge`` processes the tests start."""
    os.environ.setdefault(INSTANCE_WAIT_ENV, str(INSTANCE_WAIT))


def _unit(item: pytest.Item) -> str:
    """The item's xdist work unit: its group, else the item alone."""
    mark = item.get_closest_marker("xdist_group")
    if mark is None:
        return item.nodeid
    return str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))


def _places(items: list[pytest.Item]) -> dict[str, tuple[int, int]]:
    """Each work unit's place: firmware units 0, 2, 4 ... and the other protocol units
    1, 3, 5 ... in collection order, then the unit tests."""
    places: dict[str, tuple[int, int]] = {}
    counts = {"firmware": 0, "protocol": 0, "unit": 0}
    for item in items:
        unit = _unit(item)
        if unit in places:
            continue
        if item.get_closest_marker("firmware") is not None:
            places[unit] = (0, 2 * counts["firmware"])
            counts["firmware"] += 1
        elif item.get_closest_marker("protocol") is not None:
            places[unit] = (0, 2 * counts["protocol"] + 1)
            counts["protocol"] += 1
        else:
            places[unit] = (1, counts["unit"])
            counts["unit"] += 1
    return places


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group and order the items for xdist (see the module docstring)."""
    for item in items:
        group = _xdist_group(item)
        if group is not None and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(group))
    places = _places(items)
    items.sort(key=lambda item: places[_unit(item)])
