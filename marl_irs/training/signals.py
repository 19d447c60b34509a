"""Stop a run cleanly on SIGINT / SIGTERM (Ctrl-C, or SLURM before pre-emption).

:class:`StopOnSignal` records the first signal; the training loop looks at
:attr:`StopOnSignal.signum` at each batch boundary, writes a checkpoint and stops. A second
signal of the same kind acts as usual (the handlers are restored after the first), so a
second Ctrl-C still stops at once.
"""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType, TracebackType

log = logging.getLogger(__name__)

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopOnSignal:
    """Context manager: while active, SIGINT/SIGTERM only set :attr:`signum`."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, object] = {}

    @property
    def name(self) -> str | None:
        """The received signal's name (``"SIGTERM"``) or ``None``."""
        return None if self.signum is None else signal.Signals(self.signum).name

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.signum = signum
        self._restore()  # a second signal acts as usual
        log.warning(
            "received %s: the run stops at the end of this batch, after a checkpoint",
            signal.Signals(signum).name,
        )

    def _restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)  # type: ignore[arg-type]
        self._old = {}

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():  # signals need it
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._restore()
