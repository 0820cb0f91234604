"""The interpretation tree of the pattern naming: pruning, ranking and its node limit."""

from __future__ import annotations

import numpy as np
import pytest

from spg.identify.interpretation import InterpretationTree, Pairs, TreeTooLarge


def _all_compatible(n: int, m: int) -> np.ndarray:
    compatible = np.ones((n, n, m, m), dtype=bool)
    compatible &= ~np.eye(m, dtype=bool)[None, None, :, :]  # one target per point
    return compatible


def test_the_two_best_interpretations_with_most_matches_are_kept() -> None:
    truth = ((0, 2), (1, 0), (2, 1))

    def score(pairs: Pairs) -> tuple[float, str] | None:
        wrong = sum(1 for pair in pairs if pair not in truth)
        return (float(wrong), "payload") if len(pairs) == 3 else (10.0 + wrong, "fewer")

    ranked = InterpretationTree(_all_compatible(3, 3), score, min_matches=2, max_nodes=10_000).run()
    assert ranked[0][1] == truth
    assert len(ranked) == 2 and ranked[0][0] == 0.0 and ranked[1][0] > 0.0
    assert all(len(r[1]) == 3 for r in ranked)  # more matches beat any fit with fewer


def test_incompatible_pairs_are_never_scored() -> None:
    compatible = _all_compatible(2, 2)
    compatible[0, 1, 0, 1] = compatible[1, 0, 1, 0] = False  # 0→0 with 1→1 disagrees
    seen: list[Pairs] = []

    def score(pairs: Pairs) -> tuple[float, None]:
        seen.append(pairs)
        return 0.0, None

    InterpretationTree(compatible, score, min_matches=2, max_nodes=100).run()
    assert seen == [((0, 1), (1, 0))]


def test_rejected_interpretations_leave_nothing() -> None:
    tree = InterpretationTree(
        _all_compatible(3, 3), lambda pairs: None, min_matches=3, max_nodes=99
    )
    assert tree.run() == []


def test_the_node_limit_stops_the_search() -> None:
    tree = InterpretationTree(
        _all_compatible(6, 6), lambda pairs: (0.0, None), min_matches=3, max_nodes=50
    )
    with pytest.raises(TreeTooLarge):
        tree.run()
    assert tree.nodes == 51
