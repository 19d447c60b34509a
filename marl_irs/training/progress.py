"""A tqdm progress bar over collected frames: frames, frames/s and the last eval R̄ sum."""

from __future__ import annotations

import sys


class Progress:
    """Progress of a run in env-steps; a no-op when disabled or when tqdm is missing."""

    def __init__(self, total_frames: int, initial: int = 0, enabled: bool = True) -> None:
        self._bar = None
        if enabled:
            try:
                from tqdm.auto import tqdm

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

    def update(self, frames: int, fps: float, eval_sum_rate: float | None) -> None:
        if self._bar is None:
            return
        self._bar.update(frames - self._last)
        self._last = frames
        post = {"fps": f"{fps:,.0f}"}
        if eval_sum_rate is not None:
            post["eval_sumR"] = f"{eval_sum_rate:.4g}"
        self._bar.set_postfix(post, refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
