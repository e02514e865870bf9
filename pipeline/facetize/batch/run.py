"""Running a batch on Dask: the cluster, one future per part, retries, resume, the report.

The driver submits `task.run_part` once per part (``pure=False``) and collects the rows
with `distributed.as_completed`. Every finished row is appended at once to a journal
(``OUTDIR/.facetize-batch.jsonl``, one JSON object per line, flushed and synced), so a
batch stopped at any point (Ctrl-C, a killed driver) loses nothing: ``--resume`` reads
the journal (and the previous report) and skips every part whose output exists and whose
input hash and options are those of an ``ok`` row.
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import time
import uuid
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError, OutputError
from .inputs import Part, file_sha256

if TYPE_CHECKING:
    import pandas as pd
    from distributed import Client

log = logging.getLogger("facetize")

#: Columns of every report row, before the keys of the `simplify` report.
BATCH_COLUMNS = (
    "input",
    "output",
    "status",
    "error",
    "error_type",
    "seconds",
    "peak_memory",
    "worker",
    "attempts",
    "input_sha256",
    "options",
)

#: The keys of the `simplify` report (README, "The report"), in its order.
REPORT_KEYS = (
    "pitch",
    "pitch_source",
    "threshold",
    "threshold_method",
    "fill",
    "grid_shape",
    "voxels",
    "surfels",
    "segments",
    "faces_in",
    "faces",
    "volume_in",
    "volume_out",
    "volume_error",
    "distance_bound",
    "distance_checked",
    "thickness",
    "valid",
    "closed",
    "timings",
    "total_seconds",
    "version",
    "units",
)

#: Statuses: ``ok`` (written), ``skipped`` (written by a previous run, ``--resume``),
#: ``failed`` (an error, a timeout, a dead worker) and ``refused`` (too big for a worker).
STATUSES = ("ok", "skipped", "failed", "refused")

#: Name of the journal in the output folder.
JOURNAL = ".facetize-batch.jsonl"

#: Memory a worker needs beyond its parts' grids (Python, numpy, OpenCascade), bytes.
WORKER_BASE_MEMORY = 2**30


def default_workers() -> int:
    """Return the number of cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def worker_memory(max_memory: int, n_workers: int) -> int:
    """Return the memory limit of each local worker, in bytes.

    Twice the grid budget (`max_memory`: the grid and what is built from it) plus
    `WORKER_BASE_MEMORY`, but no more than the machine's memory shared among the workers.
    """
    want = 2 * int(max_memory) + WORKER_BASE_MEMORY
    try:
        import psutil

        share = int(psutil.virtual_memory().total // max(1, n_workers))
    except ImportError:  # pragma: no cover - psutil comes with distributed
        return want
    return min(want, share)


@contextmanager
def cluster_client(
    *,
    client: Client | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    max_memory: int = 2 * 2**30,
    retries: int = 1,
) -> Iterator[tuple[Client, bool]]:
    """Yield ``(client, local)``: the given client, one to `scheduler`, or a local cluster.

    The local cluster listens on 127.0.0.1 only, with `workers` worker processes (default
    one per core) of one thread each and `worker_memory` each; a worker that dies while
    running a part has it rescheduled up to `retries` times (Dask's
    ``distributed.scheduler.allowed-failures``). For a scheduler address (``tcp://`` or
    ``tls://``), the security settings come from Dask's configuration.
    """
    import dask
    from distributed import Client, LocalCluster

    if client is not None:
        yield client, False
        return
    if scheduler is not None:
        try:
            remote = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as err:
            raise InputError(f"--scheduler: cannot reach {scheduler}: {err}") from None
        try:
            yield remote, False
        finally:
            remote.close()
        return
    n_workers = workers or default_workers()
    settings = {
        "distributed.scheduler.allowed-failures": retries,
        "distributed.scheduler.worker-saturation": 1.0,
        "distributed.worker.memory.spill": False,
        "distributed.worker.memory.target": False,
        "distributed.logging.distributed": "error",
    }
    with dask.config.set(settings):
        cluster = LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            memory_limit=worker_memory(max_memory, n_workers),
            dashboard_address="127.0.0.1:0",  # loopback, any free port
            silence_logs=logging.ERROR,
        )
        local = Client(cluster)
    try:
        yield local, True
    finally:
        local.close()
        cluster.close()


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


def dashboard_link(client: Client) -> str | None:
    """Return the Dask dashboard's address when one is running, else None."""
    try:
        services = client.scheduler_info().get("services", {})
    except Exception:  # noqa: BLE001
        return None
    if "dashboard" not in services or not _has_bokeh():
        return None  # without bokeh the HTTP server has no dashboard pages
    return str(client.dashboard_link)


def _flat(value: Any) -> Any:
    """Return a report value as a scalar: lists and dicts become JSON strings."""
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value, sort_keys=isinstance(value, dict))
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else value
    return value


def make_row(part: Part, outcome: Mapping[str, Any], attempts: int) -> dict[str, Any]:
    """Return the report row of `part` from what `run_part` returned."""
    row: dict[str, Any] = {
        "input": str(part.input),
        "output": str(part.output),
        "status": outcome.get("status", "failed"),
        "error": outcome.get("error"),
        "error_type": outcome.get("error_type"),
        "seconds": outcome.get("seconds"),
        "peak_memory": outcome.get("peak_memory"),
        "worker": outcome.get("worker"),
        "attempts": attempts,
        "input_sha256": outcome.get("input_sha256"),
        "options": part.options_json,
    }
    report = outcome.get("report") or {}
    for key in REPORT_KEYS:
        row[key] = _flat(report.get(key))
    for key, value in report.items():
        if key not in row and key != "input":
            row[key] = _flat(value)
    return row


def read_previous(out_dir: Path, report_path: Path | None) -> dict[str, dict[str, Any]]:
    """Return the latest previous row per output path, from the journal and the report."""
    rows: dict[str, dict[str, Any]] = {}
    if report_path is not None and report_path.is_file():
        import pandas as pd

        try:
            frame = (
                pd.read_parquet(report_path)
                if report_path.suffix.lower() == ".parquet"
                else pd.read_csv(report_path, dtype=str, keep_default_na=False)
            )
        except Exception as err:  # noqa: BLE001
            raise InputError(f"{report_path}: cannot read the previous report: {err}") from None
        for record in frame.to_dict("records"):
            if record.get("output"):
                rows[str(record["output"])] = {k: _none(v) for k, v in record.items()}
    journal = out_dir / JOURNAL
    if journal.is_file():
        with open(journal, encoding="utf-8") as stream:
            for line in stream:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut short by a killed driver
                if isinstance(record, dict) and record.get("output"):
                    rows[str(record["output"])] = record
    return rows


def _none(value: Any) -> Any:
    if value == "":
        return None
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def resumable(part: Part, previous: Mapping[str, Any] | None) -> bool:
    """Return whether `part` was done by a previous run with the same input and options."""
    if previous is None or previous.get("status") not in ("ok", "skipped"):
        return False
    if previous.get("input") != str(part.input) or not part.output.is_file():
        return False
    if previous.get("options") != part.options_json:
        return False
    try:
        return previous.get("input_sha256") == file_sha256(part.input)
    except OSError:
        return False


class _Journal:
    """Rows appended one JSON line at a time, flushed and synced."""

    def __init__(self, path: Path, append: bool) -> None:
        self.path = path
        self.stream = open(path, "a" if append else "w", encoding="utf-8")

    def write(self, row: Mapping[str, Any]) -> None:
        self.stream.write(json.dumps(row, default=str) + "\n")
        self.stream.flush()
        os.fsync(self.stream.fileno())

    def close(self) -> None:
        self.stream.close()


class _Progress:
    """A tqdm bar of parts (done, failed, running, ETA), on stderr when it is a terminal."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        self.failed = 0
        self.running = 0
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="part", file=sys.stderr, dynamic_ncols=True)

    def update(self, done: int = 0, failed: int = 0, running: int | None = None) -> None:
        self.failed += failed
        if running is not None:
            self.running = running
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, running=self.running, refresh=False)
            self.bar.update(done)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _journal_rows(out_dir: Path, resume: bool, rows: Mapping[int, Mapping[str, Any]]) -> _Journal:
    """Open the journal (appending on resume) and write the rows already known."""
    out_dir.mkdir(parents=True, exist_ok=True)
    journal = _Journal(out_dir / JOURNAL, append=resume)
    for index in sorted(rows):
        journal.write(rows[index])
    return journal


def _key(part: Part) -> str:
    return f"facetize-{part.input.stem}-{uuid.uuid4().hex[:12]}"


def run_parts(
    parts: Sequence[Part],
    out_dir: Path,
    *,
    client: Client | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    timeout: float | None = None,
    retries: int = 1,
    resume: bool = False,
    report_path: Path | None = None,
    progress: bool = True,
    on_dashboard: Any = None,
) -> pd.DataFrame:
    """Run `parts` on a Dask cluster and return the report, one row per part.

    Parameters
    ----------
    parts : sequence of Part
        What to do.
    out_dir : Path
        The output folder (created once the cluster is reached); it holds the journal.
    client : distributed.Client, optional
        A client to use as is (not closed).
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:port``, ``tls://host:port``).
    workers : int, optional
        Workers of the local cluster (default one per core).
    timeout : float, optional
        Seconds a part may run (per attempt); None for no limit.
    retries : int, default 1
        Extra attempts of a part after a timeout or a crash of its process (and, on the
        local cluster, after the death of its worker).
    resume : bool, default False
        Skip the parts a previous run did with the same input bytes and options.
    report_path : Path, optional
        Where the report goes (``.csv`` or ``.parquet``), written at the end.
    progress : bool, default True
        Show a progress bar on stderr when it is a terminal.
    on_dashboard : callable, optional
        Called with the dashboard's address when one is running.

    Returns
    -------
    pandas.DataFrame
        The rows (`BATCH_COLUMNS`, then the `simplify` report's keys), in the order of
        `parts`; ``attrs["seconds"]`` is the wall time.
    """
    start = time.perf_counter()
    previous = read_previous(out_dir, report_path) if resume else {}
    rows: dict[int, dict[str, Any]] = {}
    todo: list[int] = []
    for index, part in enumerate(parts):
        before = previous.get(str(part.output))
        if resume and resumable(part, before):
            assert before is not None
            rows[index] = {**before, "status": "skipped"}
        else:
            todo.append(index)
    if not todo:
        _journal_rows(out_dir, resume, rows).close()
    else:
        with cluster_client(
            client=client,
            scheduler=scheduler,
            workers=workers,
            max_memory=max(int(parts[i].options["max_memory"]) for i in todo),
            retries=retries,
        ) as (dask_client, local):
            journal = _journal_rows(out_dir, resume, rows)  # once the cluster is there
            link = dashboard_link(dask_client)
            if link and on_dashboard is not None:
                on_dashboard(link)
            bar = _Progress(len(parts), progress)
            bar.update(done=len(rows))
            threads = None
            if local:
                threads = max(1, default_workers() // max(1, len(dask_client.nthreads())))
            try:
                _collect(dask_client, parts, todo, rows, journal, bar, timeout, retries, threads)
            finally:
                bar.close()
                journal.close()
    frame = report_frame([rows[i] for i in sorted(rows)])
    frame.attrs["seconds"] = round(time.perf_counter() - start, 3)
    if report_path is not None:
        write_report(frame, report_path)
    return frame


def _collect(
    client: Client,
    parts: Sequence[Part],
    todo: Sequence[int],
    rows: dict[int, dict[str, Any]],
    journal: _Journal,
    bar: _Progress,
    timeout: float | None,
    retries: int,
    threads: int | None,
) -> None:
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    from .task import run_part

    def submit(index: int, attempt: int) -> Any:
        part = parts[index]
        job = {
            "input": str(part.input),
            "output": str(part.output),
            "options": part.options,
            "timeout": timeout,
            "memory_limit": None,
            "threads": threads,
            "attempt": attempt,
        }
        future = client.submit(run_part, job, pure=False, key=_key(part))
        owner[future.key] = (index, attempt)
        return future

    owner: dict[str, tuple[int, int]] = {}
    futures = [submit(index, 1) for index in todo]
    pending = len(futures)
    capacity = max(1, sum(client.nthreads().values()) or 1)
    last_look = 0.0
    bar.update(running=min(pending, capacity))
    completed = as_completed(futures)
    try:
        for future in completed:
            index, attempt = owner.pop(future.key)
            part = parts[index]
            if future.status == "error":
                error = future.exception()
                if isinstance(error, KilledWorker):
                    outcome = {
                        "status": "failed",
                        "error": f"{part.input}: the worker running it died "
                        f"({error.allowed_failures + 1} times)",
                        "error_type": "KilledWorker",
                    }
                else:
                    outcome = {
                        "status": "failed",
                        "error": f"{part.input}: {type(error).__name__}: {error}",
                        "error_type": type(error).__name__,
                    }
            elif future.status == "cancelled":
                outcome = {
                    "status": "failed",
                    "error": f"{part.input}: cancelled",
                    "error_type": "Cancelled",
                }
            else:
                outcome = _result_of(future, part)
            future.release()
            if outcome.get("retryable") and attempt <= retries:
                completed.add(submit(index, attempt + 1))
                continue
            pending -= 1
            rows[index] = make_row(part, outcome, attempt)
            journal.write(rows[index])
            now = time.monotonic()
            if now - last_look > 2.0:
                capacity = max(1, sum(client.nthreads().values()) or 1)
                last_look = now
            bar.update(
                done=1,
                failed=int(rows[index]["status"] != "ok"),
                running=min(pending, capacity),
            )
    except BaseException:
        client.cancel(list(completed.futures))
        raise


def _result_of(future: Any, part: Part) -> dict[str, Any]:
    """Return the row a finished task returned, or a retryable failure if it is lost.

    A worker that dies holding a finished part's result loses it; the scheduler then
    recomputes the key, and fetching it from here has raised "bound to a different event
    loop" inside distributed. The part is then run again (its output is written
    atomically, so a second write replaces the first whole).
    """
    try:
        return future.result()
    except Exception as err:  # noqa: BLE001 - any failure to fetch is a lost result
        return {
            "status": "failed",
            "error": f"{part.input}: its result was lost with its worker ({err})",
            "error_type": "LostResult",
            "retryable": True,
        }


def report_frame(rows: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """Return `rows` as a DataFrame with the report's columns first, in their order."""
    import pandas as pd

    columns = list(BATCH_COLUMNS) + list(REPORT_KEYS)
    for row in rows:
        for key in row:
            if key not in columns:
                columns.append(key)
    return pd.DataFrame([{c: row.get(c) for c in columns} for row in rows], columns=columns)


def write_report(frame: pd.DataFrame, path: Path) -> Path:
    """Write the report to `path` (``.csv`` or ``.parquet``) atomically."""
    from ..export import write_atomically

    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise InputError(f"{path}: a report is a .csv or .parquet file")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".csv":
        return write_atomically(path, lambda temporary: frame.to_csv(temporary, index=False))
    clean = frame.copy()
    for column in clean.columns:
        if clean[column].dtype == object:
            values = [v for v in clean[column] if v is not None]
            kinds = {type(v) for v in values}
            if len(kinds) > 1 and not kinds <= {int, float}:
                clean[column] = [None if v is None else str(v) for v in clean[column]]
    try:
        return write_atomically(path, lambda temporary: clean.to_parquet(temporary, index=False))
    except ImportError as err:
        raise OutputError(f"{path}: writing parquet needs pyarrow ({err})") from None


def summary(frame: pd.DataFrame, report_path: Path | None = None, failures: int = 10) -> str:
    """Return a short table of a batch: counts, time, throughput, memory, failures."""
    counts = {status: int((frame["status"] == status).sum()) for status in STATUSES}
    total = len(frame)
    seconds = float(frame.attrs.get("seconds", 0.0))
    ran = frame[frame["status"].isin(("ok", "failed", "refused"))]
    per_part = float(ran["seconds"].astype(float).mean()) if len(ran) else 0.0
    peaks = [float(v) for v in frame["peak_memory"] if v is not None and v == v]
    rate = 60.0 * len(ran) / seconds if seconds > 0 else 0.0
    rows = [
        ("parts", f"{total}: " + ", ".join(f"{counts[s]} {s}" for s in STATUSES)),
        ("time", f"{seconds:.1f} s ({rate:.1f} parts/min run, {per_part:.2f} s per part)"),
    ]
    if peaks:
        rows.append(("peak memory", f"{max(peaks) / 2**20:.0f} MiB (largest part)"))
    if "valid" in frame:
        written = frame[frame["status"].isin(("ok", "skipped"))]
        invalid = sum(1 for v in written["valid"] if not (v is True or str(v).lower() == "true"))
        if invalid:
            rows.append(("invalid", f"{invalid} written parts failed the B-rep check"))
    if report_path is not None:
        rows.append(("report", str(report_path)))
    width = max(len(name) for name, _ in rows)
    lines = [f"{name:<{width}}  {value}" for name, value in rows]
    bad = frame[frame["status"].isin(("failed", "refused"))]
    for _, row in bad.head(failures).iterrows():
        lines.append(f"  {row['status']}: {row['error']}")
    if len(bad) > failures:
        lines.append(f"  ... and {len(bad) - failures} more (see the report)")
    return "\n".join(lines)
