"""The interpretation tree of the pattern naming (step 1 of :mod:`spg.identify.pattern`).

Each measured point is given a plan target or none, depth first.  Forward checking keeps, for
every point still to decide, only the targets compatible with all assignments so far, and a
branch is cut when it can no longer reach the largest number of matches found.  Each complete
interpretation is handed to a scoring function (the similarity confirmation of step 2); the two
best-scoring interpretations with the most matches are kept, so that the caller can tell a
unique naming from an ambiguous one (step 3).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

__all__ = ["InterpretationTree", "Pairs", "TreeTooLarge"]

T = TypeVar("T")

Pairs = tuple[tuple[int, int], ...]
"""``(point index, target index)`` of one interpretation, by point index."""


class TreeTooLarge(Exception):
    """The interpretation tree outgrew ``max_nodes``."""


class InterpretationTree(Generic[T]):
    """One depth-first search over the assignments of N points to M targets.

    Parameters
    ----------
    compatible : (N, N, M, M) ndarray of bool
        ``compatible[p, q, a, b]``: the assignments ``p→a`` and ``q→b`` agree.
    score : callable
        ``score(pairs)`` of a complete interpretation: ``(rank, payload)`` when it is acceptable
        (lower rank is better), ``None`` when it is rejected.
    min_matches : int
        Fewest assignments an interpretation needs.
    max_nodes : int
        :meth:`run` raises :class:`TreeTooLarge` after visiting this many nodes.
    """

    def __init__(
        self,
        compatible: np.ndarray,
        score: Callable[[Pairs], tuple[float, T] | None],
        *,
        min_matches: int,
        max_nodes: int,
    ) -> None:
        self._compatible = compatible
        self._score = score
        self._max_nodes = max_nodes
        self._best_count = min_matches
        self._ranked: list[tuple[float, Pairs, T]] = []
        self.nodes = 0

    def run(self) -> list[tuple[float, Pairs, T]]:
        """Search the whole tree.

        Returns
        -------
        list of (rank, pairs, payload)
            The best and the runner-up interpretation with the most matches, best first (empty
            when no interpretation of ``min_matches`` or more is acceptable).

        Raises
        ------
        TreeTooLarge
            When the search visits more than ``max_nodes`` nodes.
        """
        n, _, m, _ = self._compatible.shape
        self._visit(0, (), np.zeros(m, dtype=bool), np.ones((n, m), dtype=bool))
        return list(self._ranked)

    def _visit(self, p: int, pairs: Pairs, used: np.ndarray, allowed: np.ndarray) -> None:
        self.nodes += 1
        if self.nodes > self._max_nodes:
            raise TreeTooLarge
        n = len(allowed)
        reachable = int(np.count_nonzero((allowed[p:] & ~used).any(axis=1))) if p < n else 0
        if len(pairs) + reachable < self._best_count:
            return
        if p == n:
            self._leaf(pairs)
            return
        options = np.flatnonzero(allowed[p] & ~used)
        for a in options:
            narrowed = allowed.copy()
            narrowed[p + 1 :] &= self._compatible[p, p + 1 :, a, :]
            used[a] = True
            self._visit(p + 1, (*pairs, (p, int(a))), used, narrowed)
            used[a] = False
        self._visit(p + 1, pairs, used, allowed)

    def _leaf(self, pairs: Pairs) -> None:
        scored = self._score(pairs)
        if scored is None:
            return
        if len(pairs) > self._best_count:  # more matches beat any fit with fewer
            self._ranked = []
            self._best_count = len(pairs)
        self._ranked.append((scored[0], pairs, scored[1]))
        self._ranked.sort(key=lambda r: r[0])
        del self._ranked[2:]
