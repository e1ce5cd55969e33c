"""Where runs go, and the loop that runs a study: local worker processes, this process, or a Dask cluster.

One worker runs them in this process; more are spawned processes (``multiprocessing``'s
"spawn", as macOS and Windows require: a script calling :func:`run_study` with ``jobs > 1``
needs the ``if __name__ == "__main__":`` guard); a Dask scheduler address sends them to a
cluster through ``Client.get_executor(pure=False)``, whose workers need avs-viz installed
(the rows' ``version`` and ``commit`` say what each ran). Both go through one submit/wait
loop and give the same rows but for time, memory and provenance (:data:`~.rows.VOLATILE`).
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path

from ..config import resolve
from ..errors import AVSError, ConfigError
from ..sim import Simulation
from .report import write_report
from .rows import RUNS_FILE, RowWriter, _worker_start, read_rows, run_row
from .studyfile import STUDY_COPY, Study
from .trace import record_trace


class _InlineExecutor:
    """Runs each submitted call at once, in this process (one worker: no process to start)."""

    def submit(self, fn, *args):
        f = Future()
        try:
            f.set_result(fn(*args))
        except Exception as e:  # the caller reads it from the future, as from a pool
            f.set_exception(e)
        return f

    def shutdown(self, wait=True, cancel_futures=False):
        pass


def need_distributed():
    """Import ``distributed`` or raise the ConfigError that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise ConfigError('--scheduler needs Dask\'s distributed: pip install -e ".[cluster]"') from None
    return distributed


class _DaskExecutor:
    """A Dask cluster's concurrent.futures executor, with the client it needs."""

    def __init__(self, address):
        distributed = need_distributed()
        try:
            self.client = distributed.Client(address, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise AVSError(f"cannot reach the Dask scheduler at {address}: {e}") from None
        self.ex = self.client.get_executor(pure=False)
        self.workers = max(sum(self.client.nthreads().values()), 1)

    def submit(self, fn, *args):
        return self.ex.submit(fn, *args)

    def shutdown(self, wait=True, cancel_futures=False):
        try:
            self.ex.shutdown(wait=wait and not cancel_futures)
        finally:
            self.client.close()


def usable_cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _executor(jobs: int | None, scheduler):
    """``(executor, workers, in_process)`` for local processes (spawned) or a Dask scheduler."""
    if scheduler is not None:
        ex = _DaskExecutor(scheduler)
        return ex, ex.workers, False
    workers = jobs or usable_cores()
    if workers == 1:
        return _InlineExecutor(), 1, True
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_start
    )
    return pool, workers, False


def _completed(ex, todo: list, window: int, trace: bool, camera_thread):
    """Submit the runs (at most ``window`` in flight) and yield ``(run, future)`` as each completes."""
    pending = {}
    queue = iter(todo)
    while True:
        while len(pending) < window:
            run = next(queue, None)
            if run is None:
                break
            pending[ex.submit(run_row, run.settings, trace, camera_thread)] = run
        if not pending:
            return
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        for f in done:
            yield pending.pop(f), f


def _stop(ex) -> None:
    """Stop an executor at once: local worker processes are terminated, queued runs cancelled."""
    for proc in list((getattr(ex, "_processes", None) or {}).values()):
        proc.terminate()
    ex.shutdown(wait=False, cancel_futures=True)


@dataclass
class StudyResult:
    """What a study invocation did: rows of the study (``{key: row}``), runs computed now, timing."""

    study: Study
    rows: dict
    computed: int
    skipped: int
    failed: int
    workers: int
    wall_s: float
    not_run: list = field(default_factory=list)  # (key, reason): the executor lost them; redone next time


def run_study(
    study: Study,
    out: str | os.PathLike,
    jobs: int | None = None,
    scheduler=None,
    progress: bool = False,
    report: bool = True,
) -> StudyResult:
    """Run the study's missing rows into ``out`` (resumable), then write the report.

    Args:
        jobs: local worker processes (default: the usable cores; 1 runs in this process).
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``) instead of local processes.
        progress: show a progress bar (runs done, failures, ETA) on stderr.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / STUDY_COPY).write_text(study.source)
    writer = RowWriter(out)  # locks before reading: one study at a time in a folder
    try:
        rows = read_rows(out, repair=True)
        todo = [r for r in study.unique_runs() if r.key not in rows]
        skipped = len(study.unique_runs()) - len(todo)
        t0 = time.perf_counter()
        computed = failed = 0
        not_run = []
        workers = 1
        if todo:
            ex, workers, inline = _executor(jobs, scheduler)
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(
                    total=skipped + len(todo),
                    initial=skipped,
                    desc=study.name,
                    unit="run",
                    file=sys.stderr,
                    dynamic_ncols=True,
                    smoothing=0.05,
                )
            cam = None if inline else False  # every core runs a simulation already
            finished = False
            try:
                # in flight: one in this process; two per local worker; on a cluster enough for workers that join later
                window = 1 if inline else 2 * workers if scheduler is None else max(2 * workers, 64)
                for run, f in _completed(ex, todo, window, study.trace, cam):
                    try:
                        row, text = f.result()
                    except Exception as e:  # the worker failed, not the run: not recorded, redone next time
                        not_run.append((run.key, f"{type(e).__name__}: {e}"))
                        if type(e).__name__ == "BrokenProcessPool":
                            raise AVSError(
                                f"a worker process died ({e}); {len(rows)} rows are kept in "
                                f"{writer.path}, run the study again to finish it"
                            ) from None
                        continue
                    row["key"] = run.key  # the study's (a worker elsewhere may not see the files a setting names)
                    if text is not None:
                        (out / "traces").mkdir(exist_ok=True)
                        (out / "traces" / f"{row['key']}.csv").write_text(text)
                    writer.write(row)
                    rows[row["key"]] = row
                    computed += 1
                    failed += bool(row["error"])
                    if bar is not None:
                        bar.set_postfix(failed=failed, refresh=False)
                        bar.update()
                finished = True
            finally:
                if bar is not None:
                    bar.close()
                if finished:
                    ex.shutdown(wait=True)
                else:  # Ctrl-C or an error: stop now; the rows so far are on disk, the runs in flight redone next time
                    _stop(ex)
        wall = time.perf_counter() - t0
    finally:
        writer.close()
    res = StudyResult(
        study,
        {r.key: rows[r.key] for r in study.unique_runs() if r.key in rows},
        computed,
        skipped,
        failed,
        workers,
        wall,
        not_run,
    )
    if report:
        write_report(study, out, rows)
    return res


# ---------------------------------------------------------------------------- re-running a row
def rerun(out: str | os.PathLike, key: str, trace: str | os.PathLike | None = None):
    """Run the row ``key`` (or a unique prefix of it) of ``DIR/runs.jsonl`` again in this process; its RunResult."""
    rows = read_rows(out)
    if not rows:
        raise ConfigError(f"no rows in {Path(out) / RUNS_FILE}")
    match = [k for k in rows if k.startswith(key)] if key else []
    if len(match) != 1:
        which = "no" if not match else "more than one"
        raise ConfigError(f"{which} row of {Path(out) / RUNS_FILE} has the key {key!r}")
    run = resolve(rows[match[0]]["settings"])
    sim = Simulation(run)
    if trace is not None:
        record_trace(sim, trace)
    return sim.run()
