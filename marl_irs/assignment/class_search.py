"""A primal heuristic for the class-count model of ``exact`` (issue 13), compiled (numba):
integer counts ``k[g, m]`` (elements of class ``g`` serving train ``m``, ``sum_m k[g, m] =
|g|``) that raise ``min_m L_m``, ``L_m = sum_g (c[g, m] + k[g, m] d[g, m])``, on the model's
integer offsets ``c`` and slopes ``d`` (:func:`.multiclass.class_model_coefficients`).

CP-SAT proves the class model's bound quickly once it holds counts near the model's optimum,
but climbs there slowly from ``fast``'s counts (``docs/results_assignment.md``, "What CP-SAT
lacks on the class model is the primal"); this search supplies those counts in a few ms.

* **Chains.** The lowest train ``b`` is lifted to a target ``T``: it takes ``x1 =
  ceil((T - L_b) / d[g1, b])`` elements of a class ``g1`` from a train ``u1``; if that drops
  ``u1`` below a floor ``F`` (``L_b < F <= T``), ``u1`` takes ``x2`` elements of another class
  from a train ``u2`` (possibly ``b`` itself: a swap), which must stay at ``F`` or above. Of
  all such chains of one link (else two), the one whose lowest touched level is highest is
  made. Every touched train ends above ``L_b``, so the sorted levels rise lexicographically:
  the ascent cannot cycle. The step ``T - L_b`` starts at 1e-3 of the level and halves when no
  chain exists, down to ``STOP_REL``.
* **Kicks** (iterated local search): from the best counts, ``KICK_MOVES`` random moves of 1
  to ``KICK_SIZE`` elements, then the ascent again; kept if its minimum is at least the best
  one's. The moves come from a seeded 64-bit LCG (Knuth's MMIX constants) of the kernel's
  own: the same counts on every machine, and no generator state shared with other code.

:func:`count_search` runs it from given counts; :func:`.multiclass.class_count_search` from
the warm start and from the LP dive (:func:`.class_lp.lp_dive`) and keeps the better. Integer
arithmetic throughout (levels < 2**53: the model's coefficients are < 2**50 / (G |g|)).
"""

from __future__ import annotations

import numba
import numpy as np

#: the ascent's smallest step, relative to the lowest level
STOP_REL = 1e-7
#: a donor may end this share of the step above the lifted train's old level (1 = at ``T``)
FLOOR_SHARE = 8
#: random moves per kick
KICK_MOVES = 8
#: elements per random move at most
KICK_SIZE = 2
#: chains per ascent at most (each lifts the sorted levels; a guard, never reached in tests)
MAX_CHAINS = 100_000


@numba.njit(cache=True)
def _cdiv(a, b):  # pragma: no cover - compiled
    return -((-a) // b)


@numba.njit(cache=True)
def _best_chain(kk, di, lv, b, t, f, depth, out):  # pragma: no cover - compiled
    """The best chain of exactly ``depth`` (1 or 2) links lifting train ``b`` to ``t`` with every
    touched train at ``f`` or above (module docstring), into ``out`` rows ``(class, from, to,
    count)``; whether one exists."""
    g, m = di.shape
    best = -1
    need0 = t - lv[b]
    for g1 in range(g):
        d1 = di[g1, b]
        if d1 <= 0:
            continue
        x1 = _cdiv(need0, d1)
        nb = lv[b] + x1 * d1
        for u1 in range(m):
            if u1 == b or kk[g1, u1] < x1 or lv[u1] < f:
                continue
            nu1 = lv[u1] - x1 * di[g1, u1]
            if depth == 1:
                if nu1 >= f and min(nb, nu1) > best:
                    best = min(nb, nu1)
                    out[0, 0], out[0, 1], out[0, 2], out[0, 3] = g1, u1, b, x1
                continue
            if nu1 >= f:
                continue
            need1 = f - nu1
            for g2 in range(g):
                d2 = di[g2, u1]
                if d2 <= 0 or g2 == g1:
                    continue
                x2 = _cdiv(need1, d2)
                nu1b = nu1 + x2 * d2
                for u2 in range(m):
                    if u2 == u1:
                        continue
                    base = nb if u2 == b else lv[u2]
                    if kk[g2, u2] < x2 or (u2 != b and base < f):
                        continue
                    nu2 = base - x2 * di[g2, u2]
                    if nu2 < f:
                        continue
                    sc = min(nu2, nu1b) if u2 == b else min(min(nu2, nu1b), nb)
                    if sc > best:
                        best = sc
                        out[0, 0], out[0, 1], out[0, 2], out[0, 3] = g1, u1, b, x1
                        out[1, 0], out[1, 1], out[1, 2], out[1, 3] = g2, u2, u1, x2
    return best >= 0


@numba.njit(cache=True)
def _draw(state, n):  # pragma: no cover - compiled
    """An integer in ``[0, n)`` from the LCG state ``state [1]`` (uint64, advanced)."""
    state[0] = state[0] * np.uint64(6364136223846793005) + np.uint64(1442695040888963407)
    return np.int64((state[0] >> np.uint64(33)) % np.uint64(n))


@numba.njit(cache=True)
def _levels(kk, ci, di, lv):  # pragma: no cover - compiled
    g, m = di.shape
    for j in range(m):
        s = 0
        for c in range(g):
            s += ci[c, j] + kk[c, j] * di[c, j]
        lv[j] = s


@numba.njit(cache=True)
def _complete(kk, sizes, di, lv):  # pragma: no cover - compiled
    """Row sums to ``sizes``: a missing element goes to the lowest train, an extra one leaves the
    train that stays highest without it."""
    g, m = di.shape
    for c in range(g):
        tot = 0
        for j in range(m):
            tot += kk[c, j]
        while tot < sizes[c]:
            j = np.argmin(lv)
            kk[c, j] += 1
            lv[j] += di[c, j]
            tot += 1
        while tot > sizes[c]:
            jb = -1
            for j in range(m):
                if kk[c, j] > 0 and (jb < 0 or lv[j] - di[c, j] > lv[jb] - di[c, jb]):
                    jb = j
            kk[c, jb] -= 1
            lv[jb] -= di[c, jb]
            tot -= 1


@numba.njit(cache=True)
def _ascent(kk, di, lv, out):  # pragma: no cover - compiled
    """Chains on the lowest train until none lifts it by ``STOP_REL`` (module docstring)."""
    lo = lv.min()
    step = max(lo // 1000, 1)
    stop = max(np.int64(lo * STOP_REL), 1)
    for _ in range(MAX_CHAINS):
        b = np.argmin(lv)
        t = lv[b] + step
        f = lv[b] + max(1, step // FLOOR_SHARE)
        made = 0
        for depth in (1, 2):
            if _best_chain(kk, di, lv, b, t, f, depth, out):
                made = depth
                break
        if made == 0:
            if step <= stop:
                return
            step //= 2
            continue
        for i in range(made):
            c, fr, to, x = out[i, 0], out[i, 1], out[i, 2], out[i, 3]
            kk[c, fr] -= x
            kk[c, to] += x
            lv[fr] -= x * di[c, fr]
            lv[to] += x * di[c, to]


@numba.njit(cache=True)
def count_search(kk, ci, di, sizes, kicks, seed):  # pragma: no cover - compiled
    """The search (module docstring) from the counts ``kk [G, M]`` (int64; completed to the
    row sums ``sizes`` first), with ``kicks`` kicks drawn from the LCG seeded with ``seed``
    (``>= 0``); the best counts are written back into ``kk``. Returns their model value
    ``min_m L_m``."""
    g, m = di.shape
    state = np.full(1, np.uint64(seed))
    lv = np.zeros(m, np.int64)
    out = np.zeros((2, 4), np.int64)
    _levels(kk, ci, di, lv)
    _complete(kk, sizes, di, lv)
    _ascent(kk, di, lv, out)
    best = kk.copy()
    best_z = lv.min()
    for _ in range(kicks):
        kk[:, :] = best
        for _ in range(KICK_MOVES):
            c = _draw(state, g)
            a = _draw(state, m)
            b = _draw(state, m)
            if a != b and kk[c, a] > 0:
                x = 1 + _draw(state, min(kk[c, a], KICK_SIZE))
                kk[c, a] -= x
                kk[c, b] += x
        _levels(kk, ci, di, lv)
        _ascent(kk, di, lv, out)
        z = lv.min()
        if z >= best_z:
            best_z = z
            best[:, :] = kk
    kk[:, :] = best
    return best_z
