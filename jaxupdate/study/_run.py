"""Running a study: each realization one task on Dask's distributed scheduler, or in this process.

`study(spec, out)` reads a `jaxupdate.study/1` file (or takes a `Study`),
skips the realizations its output folder already holds, runs the others and
writes each record as it arrives, then the table, the summary and the report.
Like the command line, this module wires the file layer (`jaxupdate.io`) to
the core; the tasks themselves are `_study.run_realization`, pure functions of
the study and the realization.

Where the tasks run (Dask, `distributed`; Rocklin 2015, "Dask: parallel
computation with blocked algorithms and task scheduling"):

- `serial=True`: one after the other in this process (the reference run);
- default: a `LocalCluster` of `workers` processes (default one per core),
  one task thread and one BLAS thread each (`WORKER_ENV`);
- `scheduler="tcp://host:8786"` (or `client=`): an existing cluster, started
  by `dask scheduler` / `dask worker`, dask-jobqueue (SLURM, PBS), or any
  Dask deployment. Its workers need jaxupdate importable; the task turns on
  float64 in the worker (as the command does), and the worker's own thread
  settings apply.

A worker that dies takes its running task with it; the scheduler reruns it on
another worker (Dask's `allowed-failures`, 3 by default, before it gives up
on that task). A realization given up is reported, not written, and runs
again on the next run with the same folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle
import time
import uuid

from ._study import Realization, Study, run_realization
from ._report import report_files, summarize, table_rows

#: Settings of the local cluster's workers, set before the worker process starts so that numpy's
#: BLAS reads them: one BLAS thread per worker, one worker per core. XLA's own thread pool is left
#: as in the calling process: a single-threaded XLA sums some products in another order (Eigen
#: splits long contractions over its threads), and the least-squares fits, stopping at their
#: tolerance, turn those last bits into differences of 1e-6 between a worker and the serial run.
WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "JAX_ENABLE_X64": "1",
    # Dask's statistical profiler samples every worker thread each 10 ms: CPU a study's tasks can use.
    "DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False",
}


@dataclasses.dataclass
class StudyResult:
    """What a study run gives.

    `records` are in the order of the study's realizations (finished ones
    only); `ran` and `resumed` are the ids run now and found finished in the
    folder; `lost` those whose workers kept dying (not written: a new run
    retries them); `paths` the files written (`json`, `csv`, `summary`,
    `report`), empty without an output folder.
    """

    study: Study
    records: list[dict]
    summary: dict
    ran: list[str]
    resumed: list[str]
    lost: list[str]
    paths: dict
    wall_s: float
    engine: str


_CACHE: dict[str, Study] = {}


def _remote(blob: bytes, tag: str, realization: Realization) -> dict:
    """The task as a worker runs it: the study unpickled once per worker process, then `run_realization`."""
    from ..base._config import enable_x64

    enable_x64()  # before unpickling: the model's arrays are float64
    study = _CACHE.get(tag)
    if study is None:
        _CACHE.clear()
        study = _CACHE[tag] = pickle.loads(blob)
    return run_realization(study, realization)


def local_cluster(workers: int | None = None):
    """A `distributed.LocalCluster` of `workers` single-threaded worker processes (default: one per core)."""
    import dask
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    env.update(WORKER_ENV)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": env}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                            silence_logs=40)


def run_dask(study: Study, todo, client, sink) -> list[str]:
    """Submit one task per realization, hand each record to `sink` as it arrives; returns the ids given up.

    On an interruption (Ctrl-C) the tasks still pending are cancelled; what
    `sink` has received is kept.
    """
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    blob = pickle.dumps(study, protocol=pickle.HIGHEST_PROTOCOL)
    tag = hashlib.sha256(blob).hexdigest()  # the workers' cache key: this very study, not just its file's digest
    run = uuid.uuid4().hex[:8]  # fresh keys per run: a resumed study never meets its cancelled tasks
    # the pickled study travels with every task (10 ms of a task's overhead for the GARTEUR study's 0.91 MB,
    # benchmarks/study.py): scattered once instead, it fails where no worker is up yet (a job queue's
    # cluster) and is lost with the last worker holding it, where a task's own copy is resubmitted
    futures = {}
    for r in todo:
        fut = client.submit(_remote, blob, tag, r, key=f"jaxupdate-study-{run}-{r.id}", pure=False)
        futures[fut] = r.id
    lost = []
    try:
        for fut in as_completed(list(futures)):
            try:
                rec = fut.result()
            except KilledWorker:
                lost.append(futures[fut])
                continue
            sink(rec)
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)
    return lost


def _load(spec) -> Study:
    if isinstance(spec, Study):
        return spec
    from ._file import read_study

    return read_study(spec)


def study(
    spec,
    out=None,
    *,
    serial: bool = False,
    scheduler: str | None = None,
    workers: int | None = None,
    client=None,
    progress=None,
    on_result=None,
) -> StudyResult:
    """Run a study: every realization not yet in `out`, then the table, summary and report.

    **Arguments:**

    - `spec`: a `jaxupdate.study/1` file (TOML or JSON) or a `Study`.
    - `out`: the output folder (see `_store.py`); `None`
      writes nothing (the records are returned). Run again with the same
      folder, the study resumes: finished realizations are read back, a
      changed spec is refused.
    - `serial`: run in this process, one realization after the other.
    - `scheduler`: address of a running Dask scheduler; `client`: a
      `distributed.Client` to use (left open); else a local cluster of
      `workers` processes (default one per core), closed at the end.
    - `progress`: callable taking a one-line message; `on_result`: callable
      taking each new record (after it is written).

    **Returns:** a `StudyResult`.
    """
    t0 = time.perf_counter()
    st = _load(spec)
    say = progress or (lambda msg: None)
    store = None
    done: dict[str, dict] = {}
    if out is not None:
        from ._store import StudyStore

        store = StudyStore(out, st, inputs=[st.source])
        done = store.open()
    resumed = [r.id for r in st.realizations if r.id in done]
    todo = [r for r in st.realizations if r.id not in done]
    if resumed:
        say(f"resuming: {len(resumed)} of {len(st.realizations)} realizations already in {out}")
    new: dict[str, dict] = {}

    def sink(rec):
        if store is not None:
            store.write(rec)
        new[rec["id"]] = rec
        sel = " ".join(s["name"] for s in rec.get("selected", [])) or rec.get("error", "")
        say(f"{len(new) + len(resumed)}/{len(st.realizations)} {rec['id']} {rec['status']} on {rec.get('worker')} "
            f"({rec['time_s']:.1f} s): {sel}")
        if on_result is not None:
            on_result(rec)

    lost: list[str] = []
    engine = "serial"
    if todo and serial:
        for r in todo:
            sink(run_realization(st, r))
    elif todo:
        lost, engine = _on_dask(st, todo, sink, say, scheduler, workers, client)
    records = [done.get(r.id) or new[r.id] for r in st.realizations if r.id in done or r.id in new]
    summary = summarize(records)
    paths = {}
    if store is not None:
        header, rows = table_rows(records)
        paths = store.finish(records, summary, report_files(f"jaxupdate study: {st.name}", records, summary), header, rows)
    return StudyResult(st, records, summary, [r.id for r in todo if r.id in new], resumed, lost, paths,
                       time.perf_counter() - t0, engine)


def _on_dask(st: Study, todo, sink, say, scheduler, workers, client) -> tuple[list[str], str]:
    """Run `todo` on Dask: `client` (left open), else a client of `scheduler` or of a local cluster of
    `workers` processes (both closed at the end). **Returns:** `(lost realization ids, engine in words)`."""
    from distributed import Client

    own = None
    if client is None:
        if scheduler is not None:
            client = own = Client(scheduler)
            engine = f"dask scheduler {scheduler}"
        else:
            say(f"starting a local Dask cluster of {workers or os.cpu_count()} worker processes")
            cluster = local_cluster(workers)
            client = own = Client(cluster)
            engine = f"dask LocalCluster, {len(cluster.workers)} workers"
    else:
        engine = f"dask {client.scheduler.address}"
    try:
        say(f"{len(todo)} tasks on {len(client.scheduler_info()['workers'])} workers")
        return run_dask(st, todo, client, sink), engine
    finally:
        if own is not None:
            cluster = own.cluster
            own.close()
            if cluster is not None:
                cluster.close()
