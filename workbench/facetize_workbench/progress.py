"""Progress and cancellation: FreeCAD's progress indicator around the pipeline's stages."""

from __future__ import annotations

from types import TracebackType
from typing import Optional

from facetize.errors import FacetizeError


class Cancelled(FacetizeError):  # noqa: N818 (it is no error of the input)
    """The user stopped a run; nothing was changed in the document."""


class FreeCADProgress:
    """A ``Base.ProgressIndicator`` that advances once per stage and can be aborted.

    Used as a context manager and as the pipeline's ``progress(stage)`` callback. In the
    GUI the indicator is the status-bar progress bar, which the user aborts with Esc;
    FreeCAD then raises ``Base.FreeCADAbort`` from ``next(True)``, which becomes
    `Cancelled`. In ``freecadcmd`` it prints the percentage on the console.

    Parameters
    ----------
    title : str
        What runs, e.g. ``"facetize Box"``.
    steps : int
        How many stages the run has.
    """

    def __init__(self, title: str, steps: int) -> None:
        self.title = title
        self.steps = steps
        self._bar: Optional[object] = None

    def __enter__(self) -> FreeCADProgress:
        from FreeCAD import Base

        self._bar = Base.ProgressIndicator()
        self._bar.start(self.title, self.steps)
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __call__(self, stage: str) -> None:
        """Advance to `stage`; raise `Cancelled` when the user aborted."""
        if self._bar is None:
            return
        from FreeCAD import Base

        try:
            self._bar.next(True)
        except Base.FreeCADAbort as error:
            raise Cancelled(f"{self.title}: cancelled before {stage}") from error
