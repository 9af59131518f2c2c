"""``paets-table2``: its rows, the W against W' tests, and a tiny run end to end."""

import dataclasses
import json

import pytest

from vimpc import stats
from vimpc.experiments import paets_table2 as t2


def test_rows_are_table2_columns_with_their_aggregations():
    assert [label for label, _, _ in t2.ROWS] == list(t2.PAPER_TABLE2)
    for label, planner, aggregation in t2.ROWS:
        assert label.startswith(planner + "-")
        # W = E[f(r)] is the mean of the likelihoods; W' = f(E[r]) of the mean cost.
        want = "mean_cost" if label.endswith("-w-prime") else "mean_likelihood"
        assert aggregation == want
    # Table 2 gives ten trials per row; the quick run has as many.
    assert t2.FULL.trials == t2.QUICK.trials == 10


def _row(label, returns):
    return {"label": label, "returns": list(returns)}


def test_each_w_prime_row_is_tested_against_the_w_row_of_its_optimiser():
    rows = [
        _row("cem-w", [1.0, 2.0, 4.0]),
        _row("cem-w-prime", [10.0, 11.0, 13.0]),
        _row("mppi-w", [0.0, 5.0]),
        _row("mppi-w-prime", [3.0]),
    ]
    t2.add_w_tests(rows)
    cem = stats.welch_test([10.0, 11.0, 13.0], [1.0, 2.0, 4.0])["p_value"]
    assert rows[1]["p_value_vs_w"] == pytest.approx(cem)
    assert rows[1]["p_value_vs_w"] < 0.05
    # One trial is no test; W rows carry none.
    assert rows[3]["p_value_vs_w"] is None
    assert "p_value_vs_w" not in rows[0] and "p_value_vs_w" not in rows[2]
    # A W' row whose W row was not run gets None.
    alone = [_row("mppi-w-prime", [1.0, 2.0])]
    t2.add_w_tests(alone)
    assert alone[0]["p_value_vs_w"] is None


TINY = dataclasses.replace(
    t2.QUICK,
    loop=t2.QUICK.loop
    + (
        "task.episode_length=3",
        "planner.num_samples=8",
        "planner.horizon=3",
        "train.max_epochs=2",
    ),
    random_episodes=1,
    oracle_episodes=1,
    oracle_planner=(
        "planner.num_samples=8",
        "planner.num_iterations=1",
        "planner.horizon=3",
    ),
    data_length=10,
    trials=2,
)


def test_tiny_run_end_to_end_and_the_cached_model(tmp_path):
    only = ("mppi-w", "mppi-w-prime")
    first = t2.run_table2(out_dir=tmp_path, setting=TINY, only=only)
    assert [row["label"] for row in first["rows"]] == list(only)
    assert first["model"]["cached"] is False and first["model"]["transitions"] == 20
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["setting"]["trials"] == 2
    w, w_prime = saved["rows"]
    assert len(w["returns"]) == len(w_prime["returns"]) == 2
    assert 0.0 <= w_prime["p_value_vs_w"] <= 1.0
    assert w_prime["paper"] == t2.PAPER_TABLE2["mppi-w-prime"]
    # A second run with the same setting reuses the ensemble and its data.
    again = t2.run_table2(out_dir=tmp_path, setting=TINY, only=("mppi-w",))
    assert again["model"]["cached"] is True
    assert again["rows"][0]["returns"] == w["returns"]
