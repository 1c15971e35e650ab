"""The temporal-difference (TD) terms of the AVRIL loss, built from demonstrations and the
transition model (Chan & van der Schaar, 2021; ``docs/fitting.md``).

Index conventions: ``S`` states, ``A`` action slots, flat pair index ``s * A + a`` (as the
rows of :mod:`pm_birl.mdp`'s CSR transitions and ``Q_flat[s * A + a] = Q[s, a]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pm_birl.data.demonstrations import Demonstrations
from pm_birl.errors import DemonstrationError, ParameterError
from pm_birl.mdp import CompiledMDP

__all__ = ["TD_PAIRS", "TDTerms", "td_terms"]

#: Which pairs get a TD term: the demonstrated ones only (the paper), or every available pair.
TD_PAIRS = ("all", "demonstrated")


@dataclass(frozen=True, eq=False)
class TDTerms:
    """The TD terms of the AVRIL loss, as sparse linear maps of the flat Q table.

    Term ``j`` says ``R(s_j, a_j) ~ Q[pair[j]] - gamma * target_j`` with
    ``target_j = sum_m coef[m] * Q_flat[q_index[m]]`` over the entries ``m`` with
    ``term[m] == j`` (``Q_flat[s * A + a] = Q[s, a]``). A term with no entry has target 0
    (every successor is terminal).

    Attributes
    ----------
    pair : ndarray of int64, shape (J,)
        Flat index ``s * A + a`` of the pair whose reward term ``j`` informs.
    term, q_index : ndarray of int64, shape (M,)
        Term and flat Q index of each entry of the target map.
    coef : ndarray of float64, shape (M,)
        Weight of each entry: 1 for a demonstrated successor, ``P(s' | s, a) * pi_D(a' | s')``
        for an expected one (``pi_D`` the empirical demonstrated policy).
    sampled : ndarray of bool, shape (J,)
        True where the term uses the demonstrated successor ``(s', a')`` of its trajectory,
        False where it uses the expectation under the transition model.
    demonstrated : ndarray of bool, shape (J,)
        True where the term's pair is a demonstrated pair (False: a pair added by
        ``pairs="all"``).
    n_demo_without : int
        Demonstrated pairs that have no TD term (some non-terminal successor without a
        demonstrated action, and no demonstrated successor in the trajectory).
    n_other_without : int
        With ``pairs="all"``: available non-demonstrated pairs without a TD term, for the
        same reason.
    """

    pair: np.ndarray
    term: np.ndarray
    q_index: np.ndarray
    coef: np.ndarray
    sampled: np.ndarray
    demonstrated: np.ndarray
    n_demo_without: int
    n_other_without: int

    @property
    def n_terms(self) -> int:
        """Number of TD terms ``J``."""
        return int(self.pair.shape[0])

    def counts(self) -> dict[str, int]:
        """The number of terms of each kind and of pairs without one."""
        return {
            "td_sampled": int(self.sampled.sum()),
            "td_expected_demonstrated": int((~self.sampled & self.demonstrated).sum()),
            "td_expected_other": int((~self.demonstrated).sum()),
            "td_demo_pairs_without": int(self.n_demo_without),
            "td_other_pairs_without": int(self.n_other_without),
        }

    def target_matrix(self, n_q: int) -> np.ndarray:
        """The dense target map, shape ``(J, n_q)``: ``target = T @ Q_flat`` (for tests)."""
        T = np.zeros((self.n_terms, n_q))
        np.add.at(T, (self.term, self.q_index), self.coef)
        return T


def td_terms(mdp: CompiledMDP, demos: Demonstrations, *, pairs: str = "all") -> TDTerms:
    """Build the TD terms of the AVRIL loss from demonstrations and the transition model.

    * A demonstrated pair ``(s, a)`` followed in its trajectory by ``(s', a')`` (the next
      pair, in array order, with the same trajectory id) gets the term
      ``Q(s, a) - gamma Q(s', a')``. ``s'`` must be reachable: ``P(s' | s, a) > 0``.
    * A demonstrated pair without a demonstrated successor (the last pair of a trajectory;
      every pair of state-coverage demonstrations) gets
      ``Q(s, a) - gamma sum_{s'} P(s' | s, a) sum_{a'} pi_D(a' | s') Q(s', a')``, with
      ``pi_D(a' | s')`` the fraction of the demonstrated pairs in ``s'`` that take ``a'``
      and terminal ``s'`` contributing 0, **if** every non-terminal ``s'`` with
      ``P(s' | s, a) > 0`` has a demonstrated action. Otherwise the pair has no TD term
      (counted in ``n_demo_without``).
    * With ``pairs="all"``, every available pair of a non-terminal state that is not
      demonstrated gets the expected term on the same condition (else counted in
      ``n_other_without``).

    Parameters
    ----------
    mdp : CompiledMDP
    demos : Demonstrations
        Validated against ``mdp``.
    pairs : {"all", "demonstrated"}, default "all"

    Returns
    -------
    TDTerms

    Raises
    ------
    ParameterError
        For an unknown ``pairs``.
    DemonstrationError
        If a demonstrated successor ``s'`` cannot follow ``(s, a)`` (``P(s' | s, a) = 0``).
    """
    if pairs not in TD_PAIRS:
        raise ParameterError(f"`td_pairs` must be one of {TD_PAIRS}, got {pairs!r}")
    S, A = mdp.n_states, mdp.n_actions
    states, actions, traj = demos.states, demos.actions, demos.trajectory
    N = states.shape[0]
    # empirical demonstrated policy pi_D(a | s) and which states have one
    counts = np.zeros((S, A))
    np.add.at(counts, (states, actions), 1.0)
    n_s = counts.sum(axis=1)
    pi_d = np.divide(counts, n_s[:, None], out=np.zeros_like(counts), where=n_s[:, None] > 0)
    covered = (n_s > 0) | mdp.terminal

    # successor of each pair within its trajectory (next index with the same id)
    order = np.argsort(traj, kind="stable")
    nxt = np.full(N, -1, dtype=np.int64)
    same = traj[order[1:]] == traj[order[:-1]]
    nxt[order[:-1][same]] = order[1:][same]

    pair_l, term_l, q_l, coef_l, sampled_l, demo_l = [], [], [], [], [], []
    n_demo_without = 0

    def expected(s: int, a: int) -> tuple[np.ndarray, np.ndarray] | None:
        r = s * A + a
        lo, hi = mdp.indptr[r], mdp.indptr[r + 1]
        succ, p = mdp.indices[lo:hi], mdp.probs[lo:hi]
        live = (p > 0) & ~mdp.terminal[succ]
        if not covered[succ[live]].all():
            return None
        idx, cf = [], []
        for sp, pp in zip(succ[live], p[live], strict=True):
            acts = np.flatnonzero(pi_d[sp] > 0)
            idx.append(sp * A + acts)
            cf.append(pp * pi_d[sp, acts])
        if not idx:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        return np.concatenate(idx).astype(np.int64), np.concatenate(cf)

    def add(pair: int, q: np.ndarray, c: np.ndarray, *, sampled: bool, demo: bool) -> None:
        j = len(pair_l)
        pair_l.append(pair)
        term_l.append(np.full(q.shape[0], j, dtype=np.int64))
        q_l.append(q)
        coef_l.append(c)
        sampled_l.append(sampled)
        demo_l.append(demo)

    for i in range(N):
        s, a = int(states[i]), int(actions[i])
        k = int(nxt[i])
        if k >= 0:
            s2, a2 = int(states[k]), int(actions[k])
            r = s * A + a
            lo, hi = mdp.indptr[r], mdp.indptr[r + 1]
            if not np.any((mdp.indices[lo:hi] == s2) & (mdp.probs[lo:hi] > 0)):
                raise DemonstrationError(
                    f"pair {k} (state {s2}) follows pair {i} (state {s}, action {a}) in "
                    f"trajectory {int(traj[i])}, but P(s'={s2} | s={s}, a={a}) = 0 in this "
                    "world: consecutive pairs of a trajectory must be possible transitions"
                )
            add(s * A + a, np.array([s2 * A + a2]), np.ones(1), sampled=True, demo=True)
            continue
        e = expected(s, a)
        if e is None:
            n_demo_without += 1
            continue
        add(s * A + a, e[0], e[1], sampled=False, demo=True)

    n_other_without = 0
    if pairs == "all":
        demonstrated = counts > 0
        for s in range(S):
            if mdp.terminal[s]:
                continue
            for a in np.flatnonzero(mdp.action_mask[s] & ~demonstrated[s]):
                e = expected(s, int(a))
                if e is None:
                    n_other_without += 1
                    continue
                add(s * A + int(a), e[0], e[1], sampled=False, demo=False)

    def cat(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype=dtype)

    return TDTerms(
        pair=np.array(pair_l, dtype=np.int64),
        term=cat(term_l, np.int64),
        q_index=cat(q_l, np.int64),
        coef=cat(coef_l, np.float64),
        sampled=np.array(sampled_l, dtype=bool),
        demonstrated=np.array(demo_l, dtype=bool),
        n_demo_without=n_demo_without,
        n_other_without=n_other_without,
    )
