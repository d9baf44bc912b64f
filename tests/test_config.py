"""Configuration paths: reading and replacing a value by its path, with every error naming the
field, the TOML form of a configuration, and what a configuration file may be."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flexarm_core as fc
from flexarm_core.config import MAX_CONFIG_BYTES, allowed_text, field_metadata

PAPER = fc.load_preset("paper")


def test_replace_path_changes_one_value_and_keeps_the_rest() -> None:
    config = fc.replace_path(PAPER, "maneuver.target_deg[1]", 12.0)
    assert config.maneuver.target_deg == (45.0, 12.0)
    assert fc.get_path(config, "maneuver.target_deg[1]") == 12.0
    assert config.arm == PAPER.arm and config.controller == PAPER.controller
    assert fc.replace_path(PAPER, "maneuver.delta", 0.2).maneuver.delta == 0.2
    assert fc.replace_path(PAPER, "arm.n_modes", [3, 2]).arm.n_modes == (3, 2)


@pytest.mark.parametrize(("path", "value", "field", "needle"), [
    ("maneuver.delta", -0.1, "maneuver.delta", "[0, 10] s"),
    ("arm.link1.rho", 1e-305, "arm.link1.rho", "[0.001, 1000] kg/m"),  # not an arm
    ("maneuver.target_deg[1]", float("nan"), "maneuver.target_deg[1]", "[-360, 360] deg"),
    ("controller.g13", 1.0, "controller.g13", "[-1, 1)"),
    ("arm.link1.foo", 1.0, "arm.link1.foo", "unknown key"),
    ("maneuver.target_deg[2]", 1.0, "maneuver.target_deg[2]", "no element [2]"),
    ("maneuver.delta[0]", 1.0, "maneuver.delta[0]", "no element"),
    ("maneuver", 1.0, "maneuver", "must be a table"),
    ("arm.link1.hub_radius", 0.6, "arm.link1.hub_radius", "less than arm.link1.length"),
])
def test_a_refused_value_names_its_field(path: str, value: object, field: str,
                                         needle: str) -> None:
    with pytest.raises(fc.ConfigError) as info:
        fc.replace_path(PAPER, path, value)
    assert info.value.field == field
    assert needle in str(info.value)


def test_values_that_fit_only_together_are_replaced_together() -> None:
    longer = fc.replace_paths(PAPER, {"arm.link1.hub_radius": 0.6, "arm.link1.length": 1.0})
    assert (longer.arm.link1.hub_radius, longer.arm.link1.length) == (0.6, 1.0)


def test_iter_fields_walks_every_documented_value() -> None:
    paths = {path for path, _, meta in fc.iter_fields(PAPER) if "doc" in meta}
    assert {"maneuver.delta", "arm.link2.tip_mass", "controller.kind", "arm.n_modes"} <= paths
    for path in paths:  # and the paths read back the same values
        assert fc.get_path(PAPER, path) == next(v for p, v, _ in fc.iter_fields(PAPER)
                                                if p == path)


@pytest.mark.parametrize("changes", [
    {}, {"maneuver.delta": 0.2}, {"controller.kind": "open-loop", "arm.link2.tip_mass": 0.5},
    {"maneuver.target_deg[1]": 40.0, "controller.sensor_noise.seed": 7, "name": "mine"},
])
def test_iter_changed_fields_yields_the_leaves_that_differ_in_order(changes) -> None:
    config = fc.replace_paths(PAPER, changes)
    every_leaf = [(path, value, original, meta) for (path, value, meta), (_, original, _)
                  in zip(fc.iter_fields(config), fc.iter_fields(PAPER), strict=True)
                  if value != original]
    assert list(fc.iter_changed_fields(config, PAPER)) == every_leaf
    assert {path.partition("[")[0] for path in changes} == {p for p, *_ in every_leaf}


def test_field_metadata_and_allowed_text() -> None:
    assert allowed_text(field_metadata("arm.link1.EI")) == "(0, 1e+09] N m^2"
    assert allowed_text(field_metadata("controller.kind")).startswith("one of tracking")
    assert allowed_text(field_metadata("arm.n_modes[0]")) == "an integer in [1, 6]"


def test_a_configuration_survives_its_toml_form(tmp_path) -> None:
    changed = fc.replace_paths(PAPER, {"maneuver.delta": 0.2, "controller.kind": "open-loop",
                                       "arm.n_modes": (3, 1)})
    path = tmp_path / "changed.toml"
    path.write_text(fc.config_to_toml(changed))
    assert fc.load_config(path) == changed


def test_a_config_file_is_read_up_to_max_config_bytes(tmp_path) -> None:
    text = fc.config_to_toml(PAPER) + "#"
    path = tmp_path / "padded.toml"
    path.write_text(text + "x" * (MAX_CONFIG_BYTES - len(text)))
    assert path.stat().st_size == MAX_CONFIG_BYTES
    assert fc.load_config(path) == PAPER
    path.write_text(text + "x" * (MAX_CONFIG_BYTES - len(text) + 1))
    with pytest.raises(fc.ConfigError) as info:
        fc.load_config(path)
    assert info.value.field == str(path)
    assert "larger than 1,000,000 bytes" in str(info.value)


@pytest.mark.parametrize(("content", "needle"), [
    (b"\xff\xfe\x00\x01", "not UTF-8 text (at byte 0)"),
    ('name = "café"\n'.encode("latin-1"), "not UTF-8 text (at byte 11)"),
    (b"x = " + b"[" * 10_000 + b"]" * 10_000, "nested too deeply"),
    (b"[" + b".".join([b"a"] * 10_000) + b"]", "nested too deeply"),
    (b"x = " + b"9" * 5000, "an integer with too many digits"),
    (b"[maneuver\n", "not valid TOML"),
], ids=["binary", "latin-1", "arrays", "tables", "5000 digits", "syntax"])
def test_a_file_that_is_not_a_configuration_is_refused_naming_it(content: bytes, needle: str,
                                                                 tmp_path) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(fc.ConfigError) as info:
        fc.load_config(path)
    assert info.value.field == str(path)
    assert needle in str(info.value)


def test_a_directory_is_an_os_error(tmp_path) -> None:
    with pytest.raises(IsADirectoryError):
        fc.load_config(tmp_path)


@pytest.mark.parametrize(("path", "value"), [("name", 3), ("description", ["a", {"b": 2}]),
                                             ("name", "x" * 101)])
def test_name_and_description_are_short_text(path: str, value: object) -> None:
    with pytest.raises(fc.ConfigError) as caught:
        fc.config_from_dict({path: value})
    assert caught.value.field == path and "text of at most" in str(caught.value)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(text=st.text(max_size=60))
def test_any_name_or_description_the_configuration_takes_survives_its_file(text) -> None:
    """Line breaks, quotes, backslashes and control characters included."""
    for path in ("name", "description"):
        config = fc.replace_path(PAPER, path, text)
        assert fc.config_from_toml(fc.config_to_toml(config), "a preset file") == config


# Every integer field: a pair of them (arm.n_modes) by each element, then the scalars.
INTEGER_FIELDS = [(f"{path}[{i}]" if "int_range" in meta else path,
                   meta.get("int_range") or meta["int"])
                  for path, _, meta in fc.iter_fields(PAPER) if {"int", "int_range"} & set(meta)
                  for i in ((0, 1) if "int_range" in meta else (0,))]
# What an integer field refuses beside the integers out of its range: whole-number floats
# (beyond 64 bits too), integers beyond 64 bits, and whatever is not an integer.
NOT_INTEGERS = [1e30, -1e30, 2.0, np.float64(1e30), float("inf"), float("nan"), 2**63, 2**64,
                -(2**63) - 1, 10**400, 10**5000, True, "3", None]


def test_the_integer_fields_are_the_mode_counts_the_delay_and_the_seed() -> None:
    assert [path for path, _ in INTEGER_FIELDS] == [
        "arm.n_modes[0]", "arm.n_modes[1]", "controller.delay_samples",
        "controller.sensor_noise.seed"]


@pytest.mark.parametrize(("path", "bounds"), INTEGER_FIELDS, ids=[p for p, _ in INTEGER_FIELDS])
def test_an_integer_field_refuses_all_but_an_integer_in_its_range(path: str,
                                                                  bounds: tuple[int, int]) -> None:
    lo, hi = bounds
    field, _, index = path.partition("[")
    for value in [*NOT_INTEGERS, lo - 1, hi + 1]:
        attempts = [lambda value=value: fc.replace_path(PAPER, path, value)]
        if index:  # the pair given whole names the element too
            pair = list(fc.get_path(PAPER, field))
            pair[int(index[0])] = value
            attempts.append(lambda pair=pair: fc.replace_path(PAPER, field, pair))
        for attempt in attempts:
            with pytest.raises(fc.ConfigError) as refused:
                attempt()
            assert refused.value.field == path, repr(value)[:40]
            assert f"must be an integer in [{lo}, {hi}], got " in str(refused.value)
            assert len(str(refused.value)) < 200  # a huge value is quoted cut short
    for value in (lo, hi):  # and takes its ends
        assert fc.get_path(fc.replace_path(PAPER, path, value), path) == value
