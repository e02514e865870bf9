"""The process that runs parts for a worker: ``python -m facetize.batch.child``.

It reads one job per line (JSON) on stdin and answers one line (JSON) per job on the
stdout it was started with; anything else the part prints goes to stderr. It imports
facetize and the CAD kernel once, so a worker pays that start-up once, not per part, and
the worker can stop a part (timeout, memory) by killing this process. It exits when stdin
closes or when its parent (the worker) dies, and never writes an output once its parent
is gone.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any

_CLEAR_REFS = Path("/proc/self/clear_refs")
_STATUS = Path("/proc/self/status")


def reset_peak_memory() -> bool:
    """Reset this process's peak resident memory (Linux); return whether that worked."""
    try:
        _CLEAR_REFS.write_text("5")
    except OSError:
        return False
    return True


def peak_memory(reset_worked: bool) -> int | None:
    """Return the peak resident memory in bytes since the last reset (or since start)."""
    if reset_worked:
        try:
            for line in _STATUS.read_text().splitlines():
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
        except (OSError, ValueError, IndexError):
            pass
    try:
        import resource
    except ImportError:  # pragma: no cover - not on Windows
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


class ParentGoneError(Exception):
    """The worker that started this process died: the part must not be written."""


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(3)


def run_job(job: dict[str, Any], parent: int) -> dict[str, Any]:
    """Run one part: simplify ``job["input"]`` and write ``job["output"]`` atomically.

    Parameters
    ----------
    job : dict
        ``input``, ``output``, ``options`` (`simplify` keywords) and ``max_memory``
        (the grid budget after the worker's own limit).
    parent : int
        The worker's pid; the output is not written if it is no longer the parent.

    Returns
    -------
    dict
        ``status`` (``ok``, ``failed`` or ``refused``), ``error``, ``error_type``,
        ``input_sha256``, ``report`` (the `simplify` report or None), ``peak_memory``.
    """
    from ..errors import FacetizeError, ResourceError
    from ..simplify import simplify
    from .inputs import file_sha256

    reset = reset_peak_memory()
    answer: dict[str, Any] = {
        "status": "failed",
        "error": None,
        "error_type": None,
        "input_sha256": None,
        "report": None,
    }
    try:
        answer["input_sha256"] = file_sha256(job["input"])
        options = dict(job["options"])
        options["max_memory"] = job.get("max_memory") or options.get("max_memory")
        result = simplify(job["input"], progress=False, **options)
        if os.getppid() != parent:
            raise ParentGoneError("the worker died")
        output = Path(job["output"])
        output.parent.mkdir(parents=True, exist_ok=True)
        result.export(output)
        answer.update(status="ok", report=result.report)
    except ResourceError as err:
        answer.update(status="refused", error=str(err), error_type=type(err).__name__)
    except MemoryError:
        answer.update(
            status="refused",
            error=f"{job['input']}: out of memory",
            error_type="MemoryError",
        )
    except FacetizeError as err:
        answer.update(error=str(err), error_type=type(err).__name__)
    except Exception as err:  # noqa: BLE001 - a part's failure must not end the batch
        last = traceback.extract_tb(err.__traceback__)[-1:]
        where = f" ({Path(last[0].filename).name}:{last[0].lineno})" if last else ""
        answer.update(
            error=f"{job['input']}: {type(err).__name__}: {err}{where}",
            error_type=type(err).__name__,
        )
    answer["peak_memory"] = peak_memory(reset)
    return answer


def main() -> int:
    """Serve jobs from stdin until it closes."""
    protocol = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)  # stray prints of a part go to stderr, not into the protocol
    parent = os.getppid()
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    import facetize.simplify  # noqa: F401 - pay the imports before the first part
    from facetize.backends import ocp  # noqa: F401

    protocol.write(json.dumps({"ready": os.getpid()}) + "\n")
    protocol.flush()
    for line in sys.stdin:
        if not line.strip():
            continue
        answer = run_job(json.loads(line), parent)
        protocol.write(json.dumps(answer, default=_jsonable) + "\n")
        protocol.flush()
    return 0


def _jsonable(value: Any) -> Any:
    try:
        import numpy as np

        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, np.ndarray):
            return value.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, Path):
        return str(value)
    return repr(value)


if __name__ == "__main__":
    sys.exit(main())
