"""The paper's idealized ablations: chain-MDP entropy and BC vs graph-search path length."""
from __future__ import annotations

import numpy as np
import pytest

from core.chain import chain_experiment, chain_graph, practice_chain
from core.density import entropy_bits, max_entropy_bits
from core.ideal import evaluate_ideal, ideal_experiment, toggle_play
from core.selection import RandomSelector


def test_entropy_in_bits():
    assert entropy_bits([0, 0, 0]) == 0.0
    assert entropy_bits([5, 0, 5, 0]) == pytest.approx(1.0)
    assert entropy_bits([1] * 32) == pytest.approx(max_entropy_bits(32)) == pytest.approx(5.0)
    with pytest.raises(ValueError):
        entropy_bits([1, -1])


def test_chain_graph_links_neighbours_only():
    graph = chain_graph(32)
    assert int(graph.adjacency.sum()) == 2 * 31
    assert graph.successors(0) == [1] and graph.successors(5) == [4, 6] and graph.path(0, 31) == list(range(32))


def test_graph_search_entropy_beats_a_random_walk_on_the_chain():
    result = chain_experiment(seeds=(0, 1, 2), steps=200)
    graph_search, random_walk = result.entropy_at("graph_search", 200), result.entropy_at("random_walk", 200)
    assert all(g > r for g, r in zip(graph_search, random_walk))
    assert min(graph_search) > 4.9  # 200 visits over 32 states: close to the 5-bit maximum
    summary = result.methods()
    assert summary["graph_search"]["final_entropy"]["per_seed"] == graph_search


def test_chain_curve_is_the_running_entropy():
    curve = practice_chain("random_walk", steps=50, seed=4)
    assert curve.shape == (50,) and curve[0] == 0.0 and np.all(curve <= max_entropy_bits(32))
    with pytest.raises(ValueError, match="unknown chain method"):
        practice_chain("teleport", steps=1)


def test_toggle_play_flips_one_element_per_step():
    play = toggle_play(3, 100, seed=0)
    assert play[0] == 0 and len(play) == 101
    assert all(bin(a ^ b).count("1") == 1 for a, b in zip(play[:-1], play[1:]))


def test_graph_search_paths_are_no_longer_than_bc_on_cyclic_play():
    result = ideal_experiment(element_counts=(2, 3), seeds=(0, 1, 2), n_toggles=200, repeats=10)
    two, three = result.methods(2), result.methods(3)
    assert two["graph_search"]["path_length"]["mean"] == 2.0  # the optimum for 2 elements
    assert two["graph_search"]["success_rate"]["mean"] == 1.0
    assert three["graph_search"]["path_length"]["mean"] == 3.0
    for table in (two, three):
        assert table["graph_search"]["path_length"]["mean"] < table["bc"]["path_length"]["mean"]


def test_a_random_high_level_is_evaluated_with_the_same_protocol():
    success, length = evaluate_ideal(RandomSelector(4, seed=0), 4, repeats=50)
    assert 0.0 < success < 1.0 and 2.0 < length <= 6.0
