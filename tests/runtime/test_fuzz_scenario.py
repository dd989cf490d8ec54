"""Property: a mutated scenario file (wrong types, ranges, missing tables, NaN, huge numbers,
unicode, wrong shapes) either runs or is refused with exit code 2 and one line naming the
field; never a traceback. A handful of examples by default, many under ``-m slow``."""
from __future__ import annotations

import copy
import io
import json
import math
import tomllib
import uuid

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsgen.runtime import scenario as sc
from vsgen.runtime.io.simulate_cli import simulate_main

BASE = tomllib.loads(sc.builtin_toml("S1"))


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        elif isinstance(v, list):
            for i in range(min(len(v), 3)):
                yield prefix + (k, i)


PATHS = sorted(_paths(BASE), key=repr) + [("controller", "bogus"), ("nonsense",),
                                          ("camera", "R_c_axis")]
DELETE = object()
VALUES = st.one_of(
    st.sampled_from([DELETE, None, math.nan, math.inf, -math.inf, 0, -1, 1e308, -1e308,
                     10 ** 400, 1e-320, True, "", "ünïcödé ☃", "auto", "none", [], {}, [[]],
                     [1, 2], [math.nan] * 6, [[1, 2, 3]] * 2, {"a": 1}, "S1"]),
    st.integers(min_value=-10 ** 30, max_value=10 ** 30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=7),
)


def _mutate(d, path, value):
    node = d
    for p in path[:-1]:
        if isinstance(node, dict) and p in node:
            node = node[p]
        elif isinstance(node, list) and isinstance(p, int) and p < len(node):
            node = node[p]
        else:
            return
    key = path[-1]
    if isinstance(node, dict):
        if value is DELETE:
            node.pop(key, None)
        else:
            node[key] = value
    elif isinstance(node, list) and isinstance(key, int) and key < len(node):
        if value is DELETE:
            del node[key]
        else:
            node[key] = value


def _check(tmp_path, mutations) -> int | None:
    d = copy.deepcopy(BASE)
    for path, value in mutations:
        _mutate(d, path, value)
    src = tmp_path / f"{uuid.uuid4().hex}.json"
    try:
        src.write_text(json.dumps(d), encoding="utf-8")
    except ValueError:          # e.g. an integer too long to print: not a file anyone can write
        return None
    out, err = io.StringIO(), io.StringIO()
    rc = simulate_main([str(src), "--T", "0.002", "--no-figures", "--quiet",
                        "--out", str(tmp_path / src.stem)], stdout=out, stderr=err)
    msg = err.getvalue()
    assert rc in (0, 2), (rc, msg)
    if rc == 2:
        lines = msg.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in msg, msg
        assert "field '" in msg or "--log-every" in msg, msg
    return rc


def test_the_unmutated_file_runs_and_a_bad_one_names_its_field(tmp_path):
    assert _check(tmp_path, []) == 0
    assert _check(tmp_path, [(("controller", "k"), "fast")]) == 2


MUTATIONS = st.lists(st.tuples(st.sampled_from(PATHS), VALUES), min_size=1, max_size=3)
COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                    HealthCheck.too_slow])


@settings(max_examples=12, derandomize=True, **COMMON)
@given(mutations=MUTATIONS)
def test_mutated_scenarios_run_or_name_a_field(tmp_path, mutations):
    _check(tmp_path, mutations)


@pytest.mark.slow
@settings(max_examples=400, **COMMON)
@given(mutations=MUTATIONS)
def test_mutated_scenarios_many(tmp_path, mutations):
    _check(tmp_path, mutations)
