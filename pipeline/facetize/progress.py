"""A progress bar over the stages of a run, on stderr, only where a person is watching."""

from __future__ import annotations

import sys
from types import TracebackType

#: Stages of a full run from a B-rep, the most a run has.
STAGES = ("load", "tessellate", "voxelise", "surfels", "segment", "facets", "brep")


class StageProgress:
    """A tqdm bar that advances once per stage; silent unless stderr is a terminal."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self._bar = None

    def __enter__(self) -> StageProgress:
        if self.enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=len(STAGES), unit="stage", leave=False, file=sys.stderr)
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def start(self, stage: str) -> None:
        """Show that `stage` is running."""
        if self._bar is not None:
            self._bar.set_description(stage)

    def done(self, stage: str) -> None:
        """Advance past `stage`."""
        if self._bar is not None:
            self._bar.update(1)
