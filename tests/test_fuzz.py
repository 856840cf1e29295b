"""Property-based tests of the scenario loader (hypothesis): whatever a scenario file holds, loading
it gives a :class:`Scenario` or a :class:`ScenarioError` whose every line names the file, never any
other exception. The mutations start from the packaged default scenario: values of other types and
out of range (non-finite numbers, control characters, arrays, tables, dates), deleted and unknown
keys, then the bytes truncated or garbled. No JSBSim: the budget keeps this file to a few seconds.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ast_toolkit.scenario import DEFAULT_SCENARIO_PATH, Scenario, ScenarioError, load_scenario

BASE: dict[str, Any] = tomllib.loads(DEFAULT_SCENARIO_PATH.read_text())


def _paths(node: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for key, value in node.items():
        out.append((*prefix, key))
        if isinstance(value, dict):
            out.extend(_paths(value, (*prefix, key)))
    return out


def _get(node: Any, path: tuple[str, ...]) -> Any:
    for key in path:
        node = node[key]
    return node


PATHS = _paths(BASE)
TABLES = [()] + [p for p in PATHS if isinstance(_get(BASE, p), dict)]

SCALARS = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.datetimes(),
    st.dates(),
)
#: Keys of tables: any text, and text that holds a control character (C0, DEL) somewhere.
CONTROL = st.sampled_from([chr(c) for c in (*range(0x20), 0x7F)])
KEYS = st.text(min_size=1, max_size=6) | st.tuples(st.text(max_size=3), CONTROL, st.text(max_size=3)).map("".join)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(KEYS, inner, max_size=3),
    max_leaves=6,
)
OPS = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(PATHS), VALUES),
    st.tuples(st.just("delete"), st.sampled_from(PATHS), st.none()),
    st.tuples(st.just("add"), st.sampled_from(TABLES), st.tuples(KEYS, VALUES)),
)


def _mutate(ops: list[tuple[str, Any, Any]]) -> dict[str, Any]:
    data = tomllib.loads(tomli_w.dumps(BASE))  # a deep copy
    for op, path, arg in ops:
        try:
            parent = _get(data, path[:-1]) if op != "add" else _get(data, path)
        except (KeyError, TypeError):
            continue  # an earlier operation removed or replaced the table
        if not isinstance(parent, dict):
            continue
        if op == "set":
            parent[path[-1]] = arg
        elif op == "delete":
            parent.pop(path[-1], None)
        else:
            key, value = arg
            parent[key] = value
    return data


def _check(path: Path) -> Scenario | None:
    try:
        result = load_scenario(path)
    except ScenarioError as err:
        lines = str(err).splitlines()
        assert lines, "an empty error message"
        for line in lines:
            assert line.startswith(f"{path}: "), line
            assert not _has_control(line), line  # shown escaped, never raw
        assert "errors.pydantic.dev" not in str(err)
        assert "Traceback" not in str(err)
        return None
    assert isinstance(result, Scenario)
    return result


def _numbers(node: Any):
    if isinstance(node, dict):
        for value in node.values():
            yield from _numbers(value)
    elif isinstance(node, list):
        for value in node:
            yield from _numbers(value)
    elif isinstance(node, float):
        yield node


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz") / "scenario.toml"


FUZZ = settings(max_examples=250, deadline=None, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@FUZZ
@given(ops=st.lists(OPS, min_size=1, max_size=4))
def test_mutated_keys_and_values_load_or_raise_a_scenario_error(scratch, ops):
    scratch.write_bytes(tomli_w.dumps(_mutate(ops)).encode())
    _check(scratch)


@FUZZ
@given(ops=st.lists(OPS, max_size=2), cut=st.floats(min_value=0.0, max_value=1.0))
def test_truncated_files_load_or_raise_a_scenario_error(scratch, ops, cut):
    raw = tomli_w.dumps(_mutate(ops)).encode() if ops else DEFAULT_SCENARIO_PATH.read_bytes()
    scratch.write_bytes(raw[: int(len(raw) * cut)])
    _check(scratch)


@FUZZ
@given(edits=st.lists(st.tuples(st.floats(min_value=0.0, max_value=1.0), st.integers(0, 8), st.binary(max_size=8)),
                      min_size=1, max_size=4))
def test_garbled_bytes_load_or_raise_a_scenario_error(scratch, edits):
    raw = bytearray(DEFAULT_SCENARIO_PATH.read_bytes())
    for where, dropped, inserted in edits:
        at = int(len(raw) * where)
        raw[at:at + dropped] = inserted
    scratch.write_bytes(bytes(raw))
    _check(scratch)


@FUZZ
@given(value=VALUES)
def test_any_value_of_campaign_params_loads_or_raises_a_scenario_error(scratch, value):
    data = _mutate([])
    data["campaign"]["params"] = {"x": value}
    scratch.write_bytes(tomli_w.dumps(data).encode())
    sc = _check(scratch)
    if sc is not None:
        assert all(math.isfinite(x) for x in _numbers(sc.campaign.params))
        assert not any(_has_control(k) for k in _keys(sc.campaign.params))


@FUZZ
@given(key=KEYS, value=SCALARS)
def test_a_campaign_params_key_with_a_control_character_is_refused(scratch, key, value):
    data = _mutate([])
    data["campaign"]["params"] = {"arms": [{"agent": "random", "params": {key: value}}]}
    scratch.write_bytes(tomli_w.dumps(data).encode())
    sc = _check(scratch)
    if _has_control(key):
        assert sc is None
    elif sc is not None:
        assert not any(_has_control(k) for k in _keys(sc.campaign.params))


def _has_control(text: str) -> bool:
    return any(ord(ch) < 0x20 or ord(ch) == 0x7F for ch in text)


def _keys(node: Any):
    if isinstance(node, dict):
        for key, value in node.items():
            yield key
            yield from _keys(value)
    elif isinstance(node, list):
        for value in node:
            yield from _keys(value)
