"""The progress protocol every layer reports long loops through.

It lives at the bottom of the package so that readers, the simulator and the
stages can report progress without knowing who shows it; the runner
(``hybridnav.pipeline.progress``) turns the calls into events for the CLI's bars.
"""

from __future__ import annotations

from collections.abc import Callable


class Progress:
    """Progress of one long step, reported to whatever the runner shows (rich bars, logs).

    Stages call ``ctx.progress(total, description)`` to get one of these and then
    ``advance()``; the default does nothing, so library calls outside the runner
    need no set-up.
    """

    def advance(self, steps: int = 1) -> None:
        """Mark ``steps`` more units of work done."""

    def close(self) -> None:
        """The step is finished."""


ProgressFactory = Callable[[int, str], Progress]
"""``progress(total, description)`` -> a ``Progress`` for one loop."""


def no_progress(total: int, description: str) -> Progress:
    """A progress factory that reports nothing."""
    return Progress()
