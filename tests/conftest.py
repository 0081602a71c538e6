"""Shared fixtures of the test suite, and its order and grouping for pytest-xdist.

``make test`` runs the suite on several xdist workers (``--dist loadgroup``). Tests that
must not run at the same time as each other, or that share an expensive module-scoped
fixture, are put in one ``xdist_group`` each, so that one worker runs them in turn:

- the real-firmware tests (marker ``firmware``), one group per firmware: the instance
  numbers of :func:`swarm_bridge.sitl.firmware.free_instances` are chosen by looking for
  free ports, which two workers booting the same firmware at once could both pick;
- the tests of a module sharing a module-scoped fixture (a vehicle_sim fleet), so that
  the fleet starts once.

Protocol tests are collected first and the fast unit tests last, so that the long tests
start early and the short ones fill the workers at the end.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_bridge.sitl.firmware import ARDUCOPTER, PX4

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
WIDE_SCOPES = ("module", "package", "session")


@pytest.fixture
def configs_dir() -> Path:
    """The shipped ``configs/`` directory."""
    return CONFIGS


def _firmware_kind(item: pytest.Item) -> str:
    """The firmware an item boots: its ``kind`` parameter, else the one in its name."""
    callspec = getattr(item, "callspec", None)
    params = callspec.params.values() if callspec is not None else ()
    for kind in (ARDUCOPTER, PX4):
        if kind in params or kind in item.name:
            return kind
    return ARDUCOPTER


def _xdist_group(item: pytest.Item) -> str | None:
    if item.get_closest_marker("firmware") is not None:
        return f"firmware-{_firmware_kind(item)}"
    info = getattr(item, "_fixtureinfo", None)
    if info is not None and any(d.scope in WIDE_SCOPES and d.baseid
                                for defs in info.name2fixturedefs.values() for d in defs):
        return item.nodeid.split("::", 1)[0]
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Group the items for xdist (see the module docstring); protocol tests first."""
    for item in items:
        group = _xdist_group(item)
        if group is not None and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=lambda item: item.get_closest_marker("protocol") is None)
