"""Element-to-train assignment: the max-min BILP of the paper's eq. 9 (DESIGN.md §1 step 4).

Given weights ``w[n, m] >= 0`` (element ``n`` serving train ``m``; from
:func:`marl_irs.channel.element_weights`), eq. 9 is

    max Z   s.t.   sum_m i[n, m] = 1  (every element serves one train),
                   Z <= sum_n i[n, m] w[n, m]  for every train m,   i binary.

One entry point, :func:`solve`, with four methods:

``"exact"``
    A proof-producing solver. It sandwiches the optimum ``Z*`` between the true objective of
    the best assignment found (``objective``) and a valid upper bound (``bound``), tightening
    both until they meet (or ``rel_gap`` / the deterministic work limit stops it; a wall-clock
    ``time_limit_s`` only if one is given):

    * bounds, all valid for the float weights given: the *counting bound* (train ``m`` needs
      at least ``c_m(Z)`` elements to reach ``Z``, ``c_m`` from its own sorted prefix sums, and
      ``sum_m c_m(Z) <= N``; exact for identical elements, within the element spread for the
      near-identical elements of one IRS), the LP / Lagrangian bound
      ``sum_n max_m lam_m w[n, m]`` (any ``lam`` in the simplex; this one sees conflicts between
      trains), and CP-SAT's proven bound on ceil-scaled integer weights (rescaled);
    * primal: a count-aware greedy and a local search (moves and swaps that raise the worst
      train) that, on IRS weights, usually meets the counting bound and so proves optimality
      with no search at all; otherwise OR-Tools CP-SAT on the elements (identical rows merged
      into integer counts), hinted with the best assignment;
    * several classes of alike elements (several UAV-IRSs): the class stage of
      :mod:`.multiclass` first, CP-SAT on the class counts with a valid upper model of every
      class's sorted weights (its bound) and the realisation of its counts (its primal);
    * every CP-SAT stage runs one worker with a fixed seed under ``work_limit`` deterministic
      seconds, so the result is the same on every machine.

    ``optimal=True`` means ``objective >= bound * (1 - OPT_RTOL)`` with ``OPT_RTOL = 1e-9``:
    proven optimal for the float weights given, to a relative 1e-9. Every float bound is
    inflated by ``BOUND_SLACK`` (relative 1e-11) to cover floating-point rounding of its sums.

``"fast"``
    Batched torch heuristic (``[B, N, M]`` in, tensors on the same device out) for training
    environments, with a cheap per-instance valid bound (counting bound on per-train maxima,
    a Lagrangian bound), so its gap is known. First the *class-count* solution, with no loop
    over elements: the elements of one IRS have nearly identical weight vectors, so they are
    one class whose optimal counts per train follow from the mean weights in closed form
    (water-filling plus at most ``M`` unit steps; exactly optimal for identical elements,
    within the weight spread otherwise), realised as contiguous blocks. Several clean classes
    (several UAVs) get class counts from the water-fill and class trades
    (:func:`.counts.class_counts`); instances without clean classes (unstructured weights) that
    stay far from their bound are refined by a sequential greedy over elements, improving moves
    and price-based (LP-dual) assignments.

``"equal"``
    The paper's OU-SI / static scheme: a fixed equal split, element ``n`` to train
    ``floor(n M / N)`` (contiguous blocks of ``N/M`` elements, sizes differing by at most one).

``"random"``
    The paper's OU-RI scheme: every element to a uniformly random train (seeded).

Phase design and rates go through :mod:`marl_irs.channel` (:func:`phases`, :func:`rates`).

Layout (each module imports only those before it in this list): :mod:`.base` (result type,
warnings, tolerances), :mod:`.bounds`, :mod:`.heuristics`, :mod:`.cpsat`, :mod:`.counts`,
:mod:`.classes`, :mod:`.refine`, :mod:`.fast`, :mod:`.multiclass`, :mod:`.exact`, :mod:`.fixed`,
:mod:`.wrappers`
(``phases`` / ``rates``), :mod:`.api` (:func:`solve`, :func:`objective_of`), then
:mod:`.incoherent_exact` and :mod:`.incoherent` (:func:`solve_incoherent`: the max-min when
several UAVs' signals add in power, docs/model.md "Combining across UAVs").
"""

from marl_irs.assignment.api import (
    DEFAULT_TIME_LIMIT_S,
    METHODS,
    objective_of,
    solve,
    solve_fast_unchecked,
)
from marl_irs.assignment.base import (
    BOUND_SLACK,
    OPT_RTOL,
    Assignment,
    AssignmentNotProvenWarning,
    AssignmentTimeLimitWarning,
    AssignmentWorkLimitWarning,
)
from marl_irs.assignment.bounds import (
    LP_NEWTON_GROUPS,
    LP_NEWTON_MU,
    count_bound,
    lagrangian_bound,
)
from marl_irs.assignment.classes import (
    CLASS_SWAP_ROUNDS,
    FAST_CLASS_RTOL,
    FAST_MAX_CLASSES,
    fast_factored,
)
from marl_irs.assignment.counts import count_split
from marl_irs.assignment.exact import CPSAT_MAX_PAIRS, DEFAULT_WORK_LIMIT, LP_NEWTON_MIN_N
from marl_irs.assignment.fast import FAST_CHUNK
from marl_irs.assignment.incoherent import (
    INCOHERENT_ROUNDS_PER_PAIR,
    incoherent_served,
    solve_incoherent,
)
from marl_irs.assignment.incoherent_exact import INCOHERENT_ELEMENT_MAX_PAIRS
from marl_irs.assignment.refine import FAST_REFINE_GAP
from marl_irs.assignment.wrappers import phases, rates

__all__ = [
    "Assignment",
    "AssignmentNotProvenWarning",
    "AssignmentTimeLimitWarning",
    "AssignmentWorkLimitWarning",
    "DEFAULT_WORK_LIMIT",
    "BOUND_SLACK",
    "CLASS_SWAP_ROUNDS",
    "CPSAT_MAX_PAIRS",
    "DEFAULT_TIME_LIMIT_S",
    "FAST_CHUNK",
    "FAST_CLASS_RTOL",
    "FAST_MAX_CLASSES",
    "FAST_REFINE_GAP",
    "INCOHERENT_ELEMENT_MAX_PAIRS",
    "INCOHERENT_ROUNDS_PER_PAIR",
    "LP_NEWTON_GROUPS",
    "LP_NEWTON_MIN_N",
    "LP_NEWTON_MU",
    "METHODS",
    "OPT_RTOL",
    "count_bound",
    "count_split",
    "fast_factored",
    "incoherent_served",
    "lagrangian_bound",
    "objective_of",
    "phases",
    "rates",
    "solve",
    "solve_fast_unchecked",
    "solve_incoherent",
]
