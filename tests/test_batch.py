"""facetize batch: many parts on a Dask cluster, failures per part, resume, a scheduler."""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import cadquery as cq
import pytest

pytest.importorskip("distributed")
pd = pytest.importorskip("pandas")

import facetize  # noqa: E402
from facetize.backends import ocp  # noqa: E402
from facetize.batch.inputs import file_sha256, normalise_options  # noqa: E402
from facetize.batch.run import BATCH_COLUMNS, JOURNAL, REPORT_KEYS  # noqa: E402
from facetize.batch.task import run_part  # noqa: E402
from facetize.cli import main  # noqa: E402

RESOLUTION = 32


def _box(rng: random.Random) -> cq.Workplane:
    return cq.Workplane("XY").box(rng.uniform(15, 40), rng.uniform(15, 40), rng.uniform(12, 30))


def _prism(rng: random.Random) -> cq.Workplane:
    sides = rng.choice((3, 5, 6))
    return cq.Workplane("XY").polygon(sides, rng.uniform(25, 40)).extrude(rng.uniform(12, 30))


def _l_shape(rng: random.Random) -> cq.Workplane:
    a, b = rng.uniform(30, 40), rng.uniform(25, 35)
    outline = [(0, 0), (a, 0), (a, 12), (14, 12), (14, b), (0, b)]
    return cq.Workplane("XY").polyline(outline).close().extrude(rng.uniform(15, 25))


def make_part(rng: random.Random) -> cq.Workplane:
    """A box, prism or L-shape at a random orientation."""
    shape = rng.choice((_box, _prism, _l_shape))(rng)
    axis = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.1, 1))
    return shape.rotate((0, 0, 0), axis, rng.uniform(0, 90))


def write_parts(folder: Path, count: int, seed: int = 0) -> list[Path]:
    """Write `count` STEP parts into `folder` and two subfolders; return their paths."""
    rng = random.Random(seed)
    paths = []
    for index in range(count):
        sub = folder / ("" if index % 3 == 0 else f"group{index % 3}")
        sub.mkdir(parents=True, exist_ok=True)
        path = sub / f"part{index:03d}.step"
        cq.exporters.export(make_part(rng), str(path))
        paths.append(path)
    return paths


def write_bad_files(folder: Path, good: Path) -> list[Path]:
    """A truncated STEP, a text file called .stl and an empty .obj."""
    folder.mkdir(parents=True, exist_ok=True)
    truncated = folder / "truncated.step"
    text = good.read_text()
    truncated.write_text(text[: len(text) // 3])
    fake = folder / "notes.stl"
    fake.write_text("this is a text file, not a mesh\n")
    empty = folder / "empty.obj"
    empty.write_text("")
    return [truncated, fake, empty]


@pytest.fixture(scope="module")
def parts(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path], list[Path]]:
    folder = tmp_path_factory.mktemp("parts")
    good = write_parts(folder, 50)
    bad = write_bad_files(folder / "bad", good[0])
    return folder, good, bad


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster

    cluster = LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=50,
    )
    with Client(cluster) as dask_client:
        yield dask_client
    cluster.close()


def expected_output(folder: Path, out: Path, path: Path) -> Path:
    return (out / path.relative_to(folder)).with_suffix(".step")


def test_importing_facetize_imports_no_dask() -> None:
    code = "import sys, facetize; print('dask' in sys.modules or 'pandas' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.strip() == "False", result.stderr
    assert callable(facetize.batch)


def test_local_cluster_is_loopback_only_with_memory_from_max_memory() -> None:
    from facetize.batch.run import cluster_client, worker_memory

    with cluster_client(workers=2, max_memory=2**30, retries=2) as (dask_client, local):
        assert local
        info = dask_client.scheduler_info()
        assert info["address"].startswith("tcp://127.0.0.1:")
        assert len(info["workers"]) == 2
        for address, worker in info["workers"].items():
            assert address.startswith("tcp://127.0.0.1:")
            assert worker["nthreads"] == 1
            assert worker["memory_limit"] == worker_memory(2**30, 2) == 3 * 2**30
        allowed = dask_client.run_on_scheduler(
            lambda dask_scheduler: dask_scheduler.allowed_failures
        )
        assert allowed == 2


def test_fifty_parts_and_bad_files(parts, client, tmp_path: Path) -> None:
    folder, good, bad = parts
    out = tmp_path / "out"
    report = tmp_path / "report.csv"
    frame = facetize.batch(
        folder, out, client=client, resolution=RESOLUTION, report=report, progress=False
    )
    assert len(frame) == len(good) + len(bad)
    assert list(frame.columns[: len(BATCH_COLUMNS)]) == list(BATCH_COLUMNS)
    assert set(REPORT_KEYS) <= set(frame.columns)
    rows = {Path(row["input"]): row for row in frame.to_dict("records")}
    workers = set()
    for path in good:
        row = rows[path.resolve()]
        assert row["status"] == "ok", row["error"]
        target = expected_output(folder, out, path)
        assert Path(row["output"]) == target.resolve() and target.is_file()
        shape = ocp.read_shape(target)
        info = ocp.shape_report(shape)
        assert info["valid"] and info["faces"] >= 5
        assert row["valid"] is True and row["closed"] is True
        assert row["faces"] == info["faces"]
        assert row["input_sha256"] == file_sha256(path)
        assert json.loads(row["options"])["resolution"] == RESOLUTION
        assert max(json.loads(row["grid_shape"])) >= RESOLUTION
        assert row["seconds"] > 0 and row["peak_memory"] > 2**20
        assert row["volume_error"] < 0.2
        workers.add(row["worker"])
    assert len(workers) == 2  # both workers took parts
    for path in bad:
        row = rows[path.resolve()]
        assert row["status"] == "failed"
        assert row["error"].startswith(str(path.resolve()))
        assert row["error_type"] == "InputError"
        assert not expected_output(folder, out, path).exists()
        assert all(pd.isna(row[key]) for key in ("faces", "valid", "pitch"))
    written = pd.read_csv(report)
    assert list(written.columns) == list(frame.columns)
    assert sorted(written["input"]) == sorted(frame["input"])
    assert (written["status"] == "ok").sum() == len(good)
    assert not list(out.rglob(".*.step"))  # no temporary file left behind


def test_cli_exit_status_resume_and_parquet(parts, tmp_path: Path, capsys) -> None:
    folder, good, bad = parts
    inputs = tmp_path / "in"
    inputs.mkdir()
    for path in good[:4] + bad[:1]:
        (inputs / path.name).write_bytes(path.read_bytes())
    out = tmp_path / "out"
    report = tmp_path / "report.parquet"
    args = [
        "batch",
        str(inputs),
        "-o",
        str(out),
        "--resolution",
        str(RESOLUTION),
        "--workers",
        "2",
        "--report",
        str(report),
    ]
    assert main(args) == 1
    printed = capsys.readouterr().out
    assert "5: 4 ok, 0 skipped, 1 failed, 0 refused" in printed
    assert "truncated.step: not a readable STEP file" in printed
    first = pd.read_parquet(report)
    assert dict(first["status"].value_counts()) == {"ok": 4, "failed": 1}
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("*.step")}
    assert len(stamps) == 4
    (inputs / bad[0].name).unlink()
    assert main(args + ["--resume", "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    again = pd.read_parquet(report)
    assert list(again["status"]) == ["skipped"] * 4
    assert {p: p.stat().st_mtime_ns for p in out.glob("*.step")} == stamps
    # Changed options or changed bytes: the part is done again.
    changed = inputs / good[0].name
    changed.write_bytes(good[1].read_bytes())
    assert main(args + ["--resume", "--quiet"]) == 0
    third = pd.read_parquet(report).set_index("input")
    assert third.loc[str(changed.resolve()), "status"] == "ok"
    assert (third["status"] == "skipped").sum() == 3
    coarser = [a if a != str(RESOLUTION) else "24" for a in args]
    assert main(coarser + ["--resume", "--quiet"]) == 0
    fourth = pd.read_parquet(report)
    assert list(fourth["status"]) == ["ok"] * 4
    assert all(json.loads(o)["resolution"] == 24 for o in fourth["options"])


def test_bad_arguments_exit_2(parts, tmp_path: Path, capsys) -> None:
    folder, good, _ = parts
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    manifest = tmp_path / "bad.csv"
    manifest.write_text("input,colour\npart.step,red\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = [
        ([str(empty), "-o", str(tmp_path / "o")], "no input found"),
        ([str(tmp_path / "missing.step"), "-o", str(tmp_path / "o")], "no such file"),
        ([str(good[0]), "-o", str(a_file)], "output folder is a file"),
        (["--manifest", str(manifest), "-o", str(tmp_path / "o")], "unknown column 'colour'"),
        ([str(good[0]), "-o", str(tmp_path / "o"), "--workers", "0"], "workers"),
        ([str(good[0]), "-o", str(tmp_path / "o"), "--timeout", "-1"], "timeout"),
        ([str(good[0]), "-o", str(tmp_path / "o"), "--report", "r.json"], ".csv or .parquet"),
        (
            [str(good[0]), "-o", str(tmp_path / "o"), "--pitch", "1", "--resolution", "9"],
            "not both",
        ),
        ([str(good[0]), "-o", str(tmp_path / "o"), "--max-memory", "lots"], "max-memory"),
    ]
    for args, message in cases:
        assert main(["batch", *args]) == 2, args
        error = capsys.readouterr().err
        assert error.startswith("facetize: error:") and message in error, (args, error)
    assert not (tmp_path / "o").exists()
    with pytest.raises(facetize.InputError, match="unknown option 'colour'"):
        facetize.batch(good[0], tmp_path / "o", colour="red")
    with pytest.raises(facetize.InputError, match="resolution must be an integer"):
        facetize.batch(good[0], tmp_path / "o", resolution=2)


def test_manifest_options_and_outputs(parts, client, tmp_path: Path) -> None:
    _, good, _ = parts
    manifest = tmp_path / "parts.csv"
    (tmp_path / "sub").mkdir()
    local = tmp_path / "sub" / "here.step"
    local.write_bytes(good[8].read_bytes())
    manifest.write_text(
        "input,output,resolution,pitch,fill\n"
        "sub/here.step,,,,\n"
        f"{good[0]},custom/name.stl,24,,\n"
        f"{good[1]},,,2.5,parity\n"
        f"{good[2]},,,,\n"
    )
    out = tmp_path / "out"
    frame = facetize.batch(
        [], out, client=client, manifest=manifest, resolution=RESOLUTION, progress=False
    )
    assert list(frame["status"]) == ["ok"] * 4
    here, first, second, third = frame.to_dict("records")
    assert Path(here["input"]) == local.resolve()
    assert Path(here["output"]) == (out / "sub" / "here.step").resolve()
    assert Path(first["output"]) == (out / "custom" / "name.stl").resolve()
    assert (out / "custom" / "name.stl").is_file()
    assert json.loads(first["options"])["resolution"] == 24
    assert json.loads(second["options"])["pitch"] == 2.5
    assert json.loads(second["options"])["resolution"] is None
    assert second["pitch"] == 2.5 and second["fill"] == "parity"
    assert json.loads(third["options"])["resolution"] == RESOLUTION
    assert Path(third["output"]) == (out / good[2].with_suffix(".step").name).resolve()


def test_options_apply_to_the_parts_they_fit(parts, client, tmp_path: Path) -> None:
    import numpy as np

    _, good, _ = parts
    inputs = tmp_path / "in"
    inputs.mkdir()
    (inputs / "part.step").write_bytes(good[7].read_bytes())
    volume = np.zeros((24, 20, 16), dtype=np.uint8)
    volume[4:20, 3:17, 2:14] = 200
    np.save(inputs / "scan.npy", volume)
    frame = facetize.batch(
        inputs,
        tmp_path / "out",
        client=client,
        resolution=RESOLUTION,
        threshold=100,
        fill="parity",
        progress=False,
    )
    rows = {Path(r["input"]).name: r for r in frame.to_dict("records")}
    assert rows["part.step"]["status"] == "ok", rows["part.step"]["error"]
    assert rows["scan.npy"]["status"] == "ok", rows["scan.npy"]["error"]
    assert rows["scan.npy"]["threshold"] == 100 and rows["scan.npy"]["faces"] == 6
    assert rows["scan.npy"]["volume_out"] == pytest.approx(16 * 14 * 12)
    assert rows["part.step"]["fill"] == "parity" and pd.isna(rows["part.step"]["threshold"])


def test_timeout_stops_the_part_and_the_worker_goes_on(parts, client, tmp_path: Path) -> None:
    _, good, _ = parts
    manifest = tmp_path / "parts.csv"
    manifest.write_text(f"input,resolution\n{good[3]},600\n{good[4]},{RESOLUTION}\n")
    out = tmp_path / "out"
    start = time.perf_counter()
    frame = facetize.batch(
        [], out, client=client, manifest=manifest, timeout=0.5, retries=1, progress=False
    )
    assert time.perf_counter() - start < 20
    slow, quick = frame.to_dict("records")
    assert slow["status"] == "failed" and slow["error_type"] == "Timeout"
    assert "timed out after 0.5 s" in slow["error"]
    # The part process was killed, not waited for (the whole part at 600 takes far
    # longer); the margin covers a loaded machine (4.5 s seen with the suite running
    # beside other jobs).
    assert slow["seconds"] < 10
    assert slow["attempts"] == 2  # retried once
    assert not Path(slow["output"]).exists()
    assert quick["status"] == "ok" and Path(quick["output"]).is_file()


def test_parts_too_big_are_refused(parts, client, tmp_path: Path) -> None:
    _, good, _ = parts
    frame = facetize.batch(
        good[5],
        tmp_path / "out",
        client=client,
        resolution=400,
        max_memory="1MiB",
        progress=False,
    )
    row = frame.iloc[0]
    assert row["status"] == "refused" and row["error_type"] == "ResourceError"
    assert "pitch" in row["error"]  # simplify's refusal suggests a pitch that fits
    options = {**json.loads(frame.iloc[0]["options"]), "resolution": RESOLUTION}
    job = {"input": str(good[5]), "output": str(tmp_path / "a.step"), "options": options}
    small = run_part({**job, "memory_limit": 1000})
    assert small["status"] == "refused" and "larger than a worker can hold" in small["error"]
    # A worker limit below what the part process needs: it is killed and refused.
    grown = run_part({**job, "memory_limit": 100 * 2**20})
    assert grown["status"] == "refused" and "needs more memory" in grown["error"]
    assert not (tmp_path / "a.step").exists()
    fine = run_part(job)
    assert fine["status"] == "ok" and (tmp_path / "a.step").is_file()


def _part_workers(old: set[int]) -> list:
    """This process's worker processes that run a part process, but for those in `old`."""
    import psutil

    found = []
    for process in psutil.Process().children(recursive=True):
        if process.pid in old:
            continue
        try:
            children = process.children()
            if any("facetize.batch.child" in " ".join(c.cmdline()) for c in children):
                found.append(process)
        except psutil.Error:
            continue
    return found


def test_local_worker_killed_mid_batch_is_retried(parts, tmp_path: Path) -> None:
    """With --retries 1 the local scheduler runs the dead worker's parts again."""
    import threading

    import psutil

    _, good, _ = parts
    inputs = tmp_path / "in"
    inputs.mkdir()
    for path in good[20:32]:
        (inputs / path.name).write_bytes(path.read_bytes())
    out = tmp_path / "out"
    killed: list = []
    old = {process.pid for process in psutil.Process().children(recursive=True)}

    finished = threading.Event()

    def kill_one() -> None:
        while not finished.is_set() and not killed:
            workers = _part_workers(old)
            if len(list(out.glob("*.step"))) >= 2 and workers:
                killed.extend(workers[0].children())
                workers[0].kill()
                killed.append(workers[0])
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one)
    killer.start()
    try:
        frame = facetize.batch(inputs, out, resolution=256, workers=2, retries=1, progress=False)
    finally:
        finished.set()
        killer.join()
    assert killed, "no worker was killed"
    assert len(frame) == 12 and frame["input"].is_unique
    assert list(frame["status"]) == ["ok"] * 12, frame[["error_type", "error"]]
    for row in frame.to_dict("records"):
        assert ocp.shape_report(ocp.read_shape(row["output"]))["valid"]
    _wait_for(
        lambda: not any(p.is_running() and p.status() != "zombie" for p in killed),
        10,
        "the killed worker and its part process to exit",
    )


def test_a_crashed_part_process_is_reported_and_replaced(parts, tmp_path: Path) -> None:
    import threading

    from facetize.batch import task

    _, good, _ = parts
    options = normalise_options({"resolution": RESOLUTION})
    quick = {"input": str(good[6]), "output": str(tmp_path / "q.step"), "options": options}
    assert run_part(quick)["status"] == "ok"
    victim = task._IDLE[-1].process.pid
    slow = {**quick, "output": str(tmp_path / "s.step"), "options": {**options, "resolution": 600}}
    rows: list = []
    thread = threading.Thread(target=lambda: rows.append(run_part(slow)))
    thread.start()
    time.sleep(1.0)
    os.kill(victim, signal.SIGKILL)
    thread.join(timeout=60)
    (row,) = rows
    assert row["status"] == "failed" and row["error_type"] == "ChildDied"
    assert row["retryable"] and "signal 9" in row["error"]
    assert not (tmp_path / "s.step").exists()
    again = run_part({**quick, "output": str(tmp_path / "r.step")})  # a fresh part process
    assert again["status"] == "ok" and task._IDLE[-1].process.pid != victim


def test_idle_part_processes_are_stopped_at_exit() -> None:
    # The worker keeps a part process for the next part; at exit none is left running
    # (Python warned "subprocess ... is still running" after the test session).
    from facetize.batch import task

    child = task._take_child(None)
    task._give_back(child)
    assert child.alive() and child in task._IDLE
    task.close_idle_children()
    assert not child.alive() and not task._IDLE
    assert child.process.stdin.closed and child.process.stdout.closed


def _start(command: list[str], env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        command,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, **(env or {})},
        start_new_session=True,
    )


def _wait_for(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def test_scheduler_kill_a_worker_then_resume(parts, tmp_path: Path) -> None:
    """A scheduler and two workers on 127.0.0.1; one worker is killed mid-batch."""
    import psutil
    from distributed import Client

    _, good, _ = parts
    inputs = tmp_path / "in"
    inputs.mkdir()
    for path in good[:16]:
        (inputs / path.name).write_bytes(path.read_bytes())
    dask = [sys.executable, "-m", "dask"]
    info = tmp_path / "scheduler.json"
    scheduler = [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"]
    processes = [
        _start(
            [*scheduler, "--scheduler-file", str(info)],
            {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"},
        )
    ]
    try:
        _wait_for(info.exists, 60, "the scheduler")
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for _ in range(2):
            processes.append(
                _start(
                    [
                        *dask,
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--no-nanny",
                        "--host",
                        "127.0.0.1",
                        "--no-dashboard",
                    ]
                )
            )
        with Client(address) as probe:
            probe.wait_for_workers(2, timeout=60)
        out = tmp_path / "out"
        report = tmp_path / "report.csv"
        args = [
            "batch",
            str(inputs),
            "-o",
            str(out),
            "--resolution",
            "256",
            "--quiet",
            "--scheduler",
            address,
            "--report",
            str(report),
        ]
        run = subprocess.Popen([sys.executable, "-m", "facetize", *args])
        _wait_for(lambda: len(list(out.glob("*.step"))) >= 3, 120, "three outputs")
        victim = psutil.Process(processes[1].pid)
        _wait_for(lambda: victim.children(), 30, "a part process on the victim")
        orphans = victim.children(recursive=True)
        os.kill(victim.pid, signal.SIGKILL)
        status = run.wait(timeout=180)
        _wait_for(
            lambda: not any(p.is_running() and p.status() != "zombie" for p in orphans),
            10,
            "the killed worker's part process to exit",
        )
        frame = pd.read_csv(report)
        assert len(frame) == 16 and frame["input"].is_unique
        failed = frame[frame["status"] != "ok"]
        assert status == (1 if len(failed) else 0)
        assert set(failed["error_type"]) <= {"KilledWorker"}
        journal = [json.loads(line) for line in (out / JOURNAL).read_text().splitlines()]
        assert sorted(r["input"] for r in journal) == sorted(frame["input"])  # one row each
        for row in frame.to_dict("records"):
            if row["status"] == "ok":
                assert ocp.shape_report(ocp.read_shape(row["output"]))["valid"]
        stamps = {
            r["output"]: Path(r["output"]).stat().st_mtime_ns
            for r in frame.to_dict("records")
            if r["status"] == "ok"
        }
        resumed = subprocess.run([sys.executable, "-m", "facetize", *args, "--resume"])
        assert resumed.returncode == 0
        after = pd.read_csv(report).set_index("output")
        for output, stamp in stamps.items():
            assert after.loc[output, "status"] == "skipped"
            assert Path(output).stat().st_mtime_ns == stamp  # nothing done twice
        for output in failed["output"]:
            assert after.loc[output, "status"] == "ok" and Path(output).is_file()
        assert not math.isnan(after["faces"].astype(float).sum())
    finally:
        for process in reversed(processes):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGTERM)
        for process in processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=20)


def test_a_result_that_cannot_be_fetched_is_a_retryable_failure(tmp_path: Path) -> None:
    # A worker that dies holding a finished part's result loses it; fetching it has
    # raised inside distributed. The part is reported as retryable, never crashes the
    # batch; a fetched result is passed through.
    from facetize.batch.inputs import Part
    from facetize.batch.run import _result_of

    class Lost:
        def result(self) -> dict:
            raise RuntimeError("<asyncio.locks.Event> is bound to a different event loop")

    class Kept:
        def result(self) -> dict:
            return {"status": "ok"}

    part = Part(tmp_path / "a.step", tmp_path / "out" / "a.step", {})
    row = _result_of(Lost(), part)
    assert row["status"] == "failed" and row["retryable"] and row["error_type"] == "LostResult"
    assert str(part.input) in row["error"] and "different event loop" in row["error"]
    assert _result_of(Kept(), part) == {"status": "ok"}
