"""bench's timing rules: hosts timed in turn (scenarios.tools.bench._best_in_turn)."""
from __future__ import annotations

import itertools

import pytest

from scenarios.tools.bench import _best_in_turn


def _clocked(times: dict[str, list[float]], calls: list[str]):
    """Runs that return their next listed time and record the order they were called in."""
    its = {name: itertools.cycle(ts) for name, ts in times.items()}

    def run(name):
        calls.append(name)
        return next(its[name])

    return {name: (lambda name=name: run(name)) for name in times}


def test_each_round_runs_every_host_once_with_the_order_rotated():
    calls: list[str] = []
    _best_in_turn(_clocked({"a": [1.0], "b": [1.0], "c": [1.0]}, calls), repeat=3, budget_s=0.0)
    assert calls == ["a", "b", "c", "b", "c", "a", "c", "a", "b"]


def test_each_host_gets_its_least_time_of_the_rounds():
    calls: list[str] = []
    best = _best_in_turn(_clocked({"ours": [0.3, 0.1, 0.2], "peer": [0.5, 0.7, 0.4]}, calls), repeat=3,
                         budget_s=0.0)
    assert best == {"ours": 0.1, "peer": 0.4}


@pytest.mark.parametrize("budget, rounds", [(0.0, 2), (0.5, 4), (100.0, 7)])
def test_rounds_go_on_while_the_runs_fit_the_budget_per_host_up_to_the_cap(budget, rounds):
    calls: list[str] = []
    # two hosts of 0.125 s a run (exact in binary): a round spends 0.25 s, the budget is budget_s per host
    _best_in_turn(_clocked({"a": [0.125], "b": [0.125]}, calls), repeat=2, budget_s=budget, cap=7)
    assert len(calls) == 2 * rounds


def test_a_host_that_raises_is_dropped_and_its_exception_kept():
    calls: list[str] = []
    runs = _clocked({"ours": [0.2, 0.1]}, calls)

    def broken():
        calls.append("broken")
        raise RuntimeError("peer crashed")

    runs["broken"] = broken
    best = _best_in_turn(runs, repeat=3, budget_s=0.0)
    assert best["ours"] == 0.1
    assert isinstance(best["broken"], RuntimeError) and str(best["broken"]) == "peer crashed"
    assert calls.count("broken") == 1 and calls.count("ours") == 3


def test_a_dropped_host_leaves_the_budget_and_a_fatal_one_raises_at_once():
    calls: list[str] = []
    runs = _clocked({"a": [0.125]}, calls)

    def broken():
        calls.append("broken")
        raise RuntimeError("peer crashed")

    runs["broken"] = broken
    # the budget is 0.5 s per host still in the rounds: a alone, 4 rounds of 0.125 s
    _best_in_turn(runs, repeat=1, budget_s=0.5, cap=20)
    assert calls.count("a") == 4
    calls.clear()
    with pytest.raises(RuntimeError, match="peer crashed"):
        _best_in_turn({"broken": broken, **_clocked({"a": [0.125]}, calls)}, repeat=3, fatal=("broken",))
    assert calls == ["broken"]
