"""A tqdm progress bar over collected frames: frames, frames/s and the last evaluation.

The bar's postfix shows the last evaluation as ``paper`` (the learned policy's Σ_k R̄(k) on the
paper scenario, bit/s), ``oracle`` (that value over the oracle's, when the run has an oracle)
and ``heldout`` (the same Σ_k R̄(k) averaged over the held-out random layouts). While the bar
is open, the log lines of the root and ``torchrl`` loggers are written above it (tqdm's
``logging_redirect_tqdm``) instead of on the bar's line.
"""

from __future__ import annotations

import contextlib
import logging
import sys

#: postfix label -> (metric name, format) of the last evaluation shown on the bar
SHOWN = {
    "paper": ("eval/paper/policy/sum_min_rate_bps", "{:.4g}"),
    "oracle": ("eval/paper/oracle_fraction", "{:.1%}"),
    "heldout": ("eval/heldout/policy/sum_min_rate_bps", "{:.4g}"),
}


def eval_postfix(metrics: dict[str, float] | None) -> dict[str, str]:
    """The :data:`SHOWN` values present in ``metrics``, formatted (``{}`` for ``None``)."""
    return {
        label: fmt.format(metrics[name])
        for label, (name, fmt) in SHOWN.items()
        if metrics and name in metrics
    }


class Progress:
    """Progress of a run in env-steps; a no-op when disabled or when tqdm is missing.

    ``total_frames`` is what the run will have collected when it ends (whole batches).
    """

    def __init__(self, total_frames: int, initial: int = 0, enabled: bool = True) -> None:
        self._bar = None
        self._stack = contextlib.ExitStack()
        if enabled:
            try:
                from tqdm.auto import tqdm
                from tqdm.contrib.logging import logging_redirect_tqdm

                self._stack.enter_context(
                    logging_redirect_tqdm([logging.root, logging.getLogger("torchrl")])
                )
                self._bar = tqdm(
                    total=total_frames,
                    initial=initial,
                    unit="frame",
                    file=sys.stderr,
                    dynamic_ncols=True,
                )
            except ImportError:  # pragma: no cover - tqdm is a dependency
                self._bar = None
        self._last = initial

    @property
    def total(self) -> int | None:
        """The bar's total (``None`` when there is no bar)."""
        return None if self._bar is None else int(self._bar.total)

    def update(self, frames: int, fps: float, last_eval: dict[str, float] | None) -> None:
        """Advance to ``frames``; show ``fps`` and :func:`eval_postfix` of ``last_eval``."""
        if self._bar is None:
            return
        self._bar.update(frames - self._last)
        self._last = frames
        post = {"fps": f"{fps:,.0f}", **eval_postfix(last_eval)}
        self._bar.set_postfix(post, refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        self._stack.close()
