"""Atomic writes, strict JSON and key=value parsing (vimpc/io.py)."""

import json
import math
import os
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import io


def _reject(token):
    raise ValueError(f"non-standard JSON token {token}")


def test_json_safe_writes_non_finite_floats_as_null():
    payload = {
        "nan": float("nan"),
        "inf": math.inf,
        "ninf": np.float32(-np.inf),
        "ok": np.float64(1.5),
        "ints": np.arange(3, dtype=np.int32),
        "jax": jnp.asarray([1.0, jnp.nan], jnp.float32),
        "nested": ({"x": (np.nan, 2)}, [np.bool_(True)]),
        "path": Path("runs") / "a.json",
        "none": None,
    }
    text = io.dumps(payload)
    # Strict: no NaN/Infinity tokens, so a strict parser and allow_nan=False accept it.
    data = json.loads(text, parse_constant=_reject)
    json.dumps(data, allow_nan=False)
    assert data == {
        "nan": None,
        "inf": None,
        "ninf": None,
        "ok": 1.5,
        "ints": [0, 1, 2],
        "jax": [1.0, None],
        "nested": [{"x": [None, 2]}, [True]],
        "path": os.path.join("runs", "a.json"),
        "none": None,
    }


def test_json_safe_refuses_other_objects():
    with pytest.raises(TypeError, match="object"):
        io.dumps({"a": object()})


def test_write_json_is_atomic_and_leaves_no_temporary_file(tmp_path):
    path = tmp_path / "sub" / "result.json"
    io.write_json(path, {"a": 1})
    io.write_json(path, {"a": float("nan")})
    assert json.loads(path.read_text(), parse_constant=_reject) == {"a": None}
    assert path.read_text().endswith("\n")
    assert os.listdir(path.parent) == ["result.json"]


def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    path = tmp_path / "result.json"
    io.write_json(path, {"a": 1})
    with pytest.raises(TypeError):
        io.write_json(path, {"a": object()})  # fails before anything is written
    with pytest.raises(RuntimeError, match="killed"):
        with io.atomic_path(path) as tmp:
            tmp.write_text('{"a": ')  # half of a file
            raise RuntimeError("killed")
    assert json.loads(path.read_text()) == {"a": 1}
    assert os.listdir(tmp_path) == ["result.json"]


def test_write_json_lines(tmp_path):
    path = io.write_json_lines(tmp_path / "m.jsonl", [{"a": 1}, {"b": np.nan}])
    assert path.read_text() == '{"a": 1}\n{"b": null}\n'


@pytest.mark.parametrize(
    "text, value",
    [
        ("5", 5),
        (" 0.5 ", 0.5),
        ("1e3", 1000.0),
        ("True", True),
        ("false", False),
        ("None", None),
        ("null", None),
        ("64,64", (64, 64)),
        ("[64, 64]", (64, 64)),
        ("[[0, 1], [2, 3]]", ((0, 1), (2, 3))),
        ("'text'", "text"),
        ("time_factorised", "time_factorised"),
        ("", ""),
    ],
)
def test_parse_value(text, value):
    assert io.parse_value(text) == value


def test_parse_assignment_splits_at_the_first_equals_sign():
    assert io.parse_assignment(" task.goal = (1, 2) ") == ("task.goal", (1, 2))
    assert io.parse_assignment("name=a=b") == ("name", "a=b")
    assert io.parse_assignments(["a=1", "b=x", "a=2"]) == {"a": 2, "b": "x"}
    assert io.parse_assignments(None) == {}
    for bad in ("novalue", "=5", " =5"):
        with pytest.raises(ValueError, match="key=value"):
            io.parse_assignment(bad)
