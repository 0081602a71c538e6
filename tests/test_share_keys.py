"""Key builders and parsers."""

from __future__ import annotations

import pytest

from swarm_bridge.share.keys import (
    alive_key,
    alive_wildcard,
    command_key,
    state_key,
    state_wildcard,
    sysid_from_key,
)


def test_builders():
    assert state_key("swarm", "alpha", 7) == "swarm/alpha/state/7"
    assert alive_key("swarm", "alpha", 255) == "swarm/alpha/alive/255"
    assert command_key("swarm", "alpha") == "swarm/alpha/command"
    assert state_wildcard("lab/swarm", "b") == "lab/swarm/b/state/*"
    assert alive_wildcard("swarm", "b") == "swarm/b/alive/*"


@pytest.mark.parametrize("sysid", [0, 256, -1, True, 1.0, "3"])
def test_builders_refuse_bad_sysid(sysid):
    with pytest.raises(ValueError):
        state_key("swarm", "a", sysid)


@pytest.mark.parametrize(("prefix", "swarm"), [
    ("", "a"), ("swarm/", "a"), ("sw*", "a"), ("swarm", ""), ("swarm", "a/b"), ("swarm", "$x"),
    ("swarm", "**"), ("a//b", "c"),
])
def test_builders_refuse_bad_segments(prefix, swarm):
    with pytest.raises(ValueError):
        command_key(prefix, swarm)


def test_parse_sysid():
    assert sysid_from_key("swarm/a/state/7") == 7
    assert sysid_from_key("swarm/a/alive/255") == 255


@pytest.mark.parametrize("key", [
    "swarm/a/state/x", "swarm/a/state/", "swarm/a/state/0", "swarm/a/state/256",
    "swarm/a/state/07", "swarm/a/state/+7", "swarm/a/state/-1", "swarm/a/state/٣",
    "swarm/a/state/7.0", "swarm/a/state/ 7",
])
def test_parse_rejects_non_numeric_or_out_of_range(key):
    with pytest.raises(ValueError):
        sysid_from_key(key)
