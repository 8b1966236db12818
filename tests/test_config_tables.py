"""The scenario table registry (pdgsim.config.tables): every range names a key of its table."""

from __future__ import annotations

import dataclasses

from pdgsim.config.scenario import loads_scenario, to_toml
from pdgsim.config.tables import SECTIONS, TABLES


def test_every_range_and_positive_vector_is_a_key_of_its_table():
    for name, table in TABLES.items():
        assert table.name == name
        keys = {f"{name}.{f.name}" for f in dataclasses.fields(table.settings)}
        assert set(table.ranges) <= keys, name
        assert set(table.positive_vectors) <= keys, name


def test_resolved_toml_lists_the_tables_in_registry_order():
    text = to_toml(loads_scenario(""))
    headers = [line[1:-1] for line in text.splitlines() if line.startswith("[")]
    assert headers == list(TABLES) == list(SECTIONS)


def test_navigation_and_descent_are_last_so_older_resolved_scenarios_only_lack_them():
    """A scenario resolved before ``[navigation]`` and ``[descent]`` existed (a plan file's
    ``scenario``) is the new resolved TOML without its last sections: it loads, in
    ``mode = "truth"`` without a descent, and resolves to itself plus those sections."""
    assert list(TABLES)[-2:] == ["navigation", "descent"]
    new = to_toml(loads_scenario(""))
    for cut in ("\n[navigation]\n", "\n[descent]\n"):
        old = new[: new.index(cut)] + "\n"
        s = loads_scenario(old)
        assert s.section("navigation").mode == "truth" and not s.section("descent").enabled
        assert to_toml(s) == new
