"""Studies on Dask: every sample of every scenario is one co-simulation on a worker.

The client (this process) reads the study and the scenarios, draws the samples, checks them
against the FMUs' model descriptions (:mod:`.plan`) and sends each worker the FMUs once, as
bytes (``Client.scatter(..., broadcast=True)``). A worker writes each FMU once into a cache
folder named by its SHA-256 (:func:`fmu_cache_dir`: private to the user), so a
cluster needs no shared file system, only this package installed. A sample runs in memory
and returns its metrics; its series is written only with ``keep_results``. Each finished
sample is appended to ``DIR/samples.csv`` at once (:mod:`.rows`); a rerun of the same study
skips what is there.
"""
from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

from components.build import PrivateCacheError, private_cache, private_folder

from ...core.errors import CosimError
from ..results import integral_squared_winch_error
from ..runner import Run, run_in_memory
from ..outputs import (check_output, check_start_over, claim_output, folder_owner,
                       start_over)
from ..schema import Study, StudyError
from .plan import FmuRef, Plan, Task, plan_study
from .rows import FINAL, METRICS, SampleLog, SampleRow, read_rows

logger = logging.getLogger(__name__)

__all__ = ["Engine", "StudyInterrupted", "engine_context", "local_fmu", "run_sample", "run_study"]


class StudyInterrupted(CosimError):
    """The study stopped before every sample ran; what ran is kept in samples.csv."""


class ClusterError(CosimError):
    """A cluster the command cannot use as given (--scheduler, --workers): bad input, nothing
    ran (exit status 2)."""

    exit_status = 2


# --- the worker side ---------------------------------------------------------------------------
def fmu_cache_dir() -> Path:
    """This user's private cache of FMUs by content hash, created when missing.

    ``$XDG_CACHE_HOME/cdpr-cosim/fmus`` (``~/.cache/cdpr-cosim/fmus`` by default,
    :func:`components.build.private_cache`); where the home folder cannot be written,
    ``<tmp>/cdpr-cosim-fmu-cache-<uid>``. The folders are created with mode 0700; one that exists
    is used only when it is a real folder (not a link) owned by this user that no one else may
    write to (:func:`components.build.check_private`, which makes it 0700).

    Raises
    ------
    CosimError
        If a folder is not private, naming it, its owner and mode.
    """
    try:
        try:
            return private_cache("fmus")
        except OSError:  # no writable home (a service account): the temporary folder
            uid = os.getuid() if hasattr(os, "getuid") else "user"
            return private_folder(Path(tempfile.gettempdir()) / f"cdpr-cosim-fmu-cache-{uid}")
    except PrivateCacheError as err:
        raise CosimError(f"FMU {err}") from None


def _read_checked(path: Path, digest: str) -> bool:
    """Whether the file at ``path`` (opened once, no link followed) has SHA-256 ``digest``."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        return False
    with os.fdopen(fd, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest() == digest


def local_fmu(ref: FmuRef, blob: bytes) -> str:
    """Path of the FMU ``ref`` in this user's cache (:func:`fmu_cache_dir`), written from
    ``blob`` when missing.

    The file's bytes are hashed at every call (each sample): a file that changed since it was
    written is logged and written again from ``blob``, never used.

    Raises
    ------
    CosimError
        If the bytes do not have the digest they were sent with, or the cache is not private.
    """
    if hashlib.sha256(blob).hexdigest() != ref.digest:
        raise CosimError(f"FMU '{ref.filename}' arrived damaged (SHA-256 is not {ref.digest})")
    target = fmu_cache_dir() / ref.digest / ref.filename
    if _read_checked(target, ref.digest):
        return str(target)
    if target.exists() or target.is_symlink():
        logger.warning("FMU cache file '%s' changed since it was written (its SHA-256 is not "
                       "%s): writing it again", target, ref.digest)
    target.parent.mkdir(mode=0o700, exist_ok=True)
    tmp = target.with_name(f".{ref.filename}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    with os.fdopen(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb") as f:
        f.write(blob)
    os.replace(tmp, target)  # atomic: another worker on this machine may write it too
    return str(target)


def _row_of(task: Task, run: Run) -> SampleRow:
    outcome = run.outcome
    if outcome.status != "completed":
        return SampleRow(task.sample, task.scenario, "failed", task.values,
                         error=outcome.error["message"], time_reached_s=outcome.time)
    metrics = {m: v for m, v in run.metrics().items() if m in METRICS}
    if "ise" in task.measures:
        metrics["ise"] = integral_squared_winch_error(run.series)
    return SampleRow(task.sample, task.scenario, "completed", task.values, metrics=metrics,
                     time_reached_s=outcome.time)


class _TaggedFmuMessages(logging.Handler):
    """The FMUs' messages of the samples, on standard error, each tagged with the scenario and
    the sample it came from (or none, when the user did not ask for them).

    One handler per process (:meth:`sample` installs it the first time) on the logger
    ``orchestrator.fmu``, which from then on never propagates (never the bare message through
    the root logger) and lets every level through; the sample each thread runs is in a
    thread-local, so samples that overlap on a worker with several threads keep their own tags.
    A thread that runs no sample has its messages handled as before: by the handlers above,
    from the level the logger had.
    """

    _lock = threading.Lock()
    _handler: "_TaggedFmuMessages | None" = None
    _current = threading.local()  # .sample: (tag, shown) of the sample this thread runs

    def __init__(self):
        super().__init__(logging.NOTSET)
        self.untagged_level = logging.NOTSET

    @classmethod
    @contextlib.contextmanager
    def sample(cls, tag: str, shown: bool):
        """While this thread runs the sample ``tag``: its FMU messages tagged, or quiet."""
        cls._install()
        previous = getattr(cls._current, "sample", None)
        cls._current.sample = (tag, shown)
        try:
            yield
        finally:
            cls._current.sample = previous

    @classmethod
    def _install(cls) -> None:
        fmu_log = logging.getLogger("orchestrator.fmu")
        with cls._lock:
            if cls._handler is None:
                cls._handler = cls()
                cls._handler.untagged_level = fmu_log.level
                fmu_log.addHandler(cls._handler)
            elif fmu_log.level != logging.DEBUG:  # set again since (a command line, in-process)
                cls._handler.untagged_level = fmu_log.level
            fmu_log.propagate = False
            fmu_log.setLevel(logging.DEBUG)

    def emit(self, record: logging.LogRecord) -> None:  # the message names its FMU instance
        sample = getattr(self._current, "sample", None)
        if sample is None:  # no sample in this thread: as if the logger still propagated
            parent = logging.getLogger("orchestrator.fmu").parent
            if record.levelno >= (self.untagged_level or parent.getEffectiveLevel()):
                parent.callHandlers(record)
        elif sample[1]:
            print(f"{sample[0]}: {record.getMessage()}", file=sys.stderr, flush=True)


def run_sample(task: Task, blobs: dict, fmu_messages: bool = False) -> SampleRow:
    """Run one sample (a complete co-simulation, in memory) and return its row; never raises.

    ``blobs``: sha256 -> FMU bytes. With ``task.results_csv`` the series is written there too.
    ``fmu_messages`` (the command line's ``-v``): print every message of the FMUs, each tagged
    with the scenario and sample; otherwise they are kept quiet, as ``run`` keeps them (a failed
    sample's reason is in its row all the same).
    """
    with _TaggedFmuMessages.sample(f"{task.scenario} sample {task.sample}", fmu_messages):
        return _run_sample(task, blobs)


def fmu_messages_wanted() -> bool:
    """Whether this (client) process shows FMU messages: the command line's ``--verbose``."""
    return logging.getLogger("orchestrator.fmu").isEnabledFor(logging.WARNING)


def _run_sample(task: Task, blobs: dict) -> SampleRow:
    started = time.perf_counter()
    try:
        fmus = {role: local_fmu(ref, blobs[ref.digest]) for role, ref in task.fmus.items()}
        scenario = dataclasses.replace(task.sample_scenario, fmus=fmus)
        if task.calibration is not None:
            from ..calibration import calibrated_scenario
            scenario = calibrated_scenario(scenario, task.calibration, task.sample)
        row = _row_of(task, run_in_memory(scenario, None, task.results_csv))
    except CosimError as exc:  # one line in samples.csv, also for several problems
        row = SampleRow(task.sample, task.scenario, "failed", task.values,
                        error="; ".join(str(exc).splitlines()))
    except Exception as exc:  # a bug or a broken environment on the worker: still one row
        row = SampleRow(task.sample, task.scenario, "failed", task.values,
                        error=f"internal error on the worker: {type(exc).__name__}: {exc}")
    return dataclasses.replace(row, wall_time_s=time.perf_counter() - started,
                               worker=f"{socket.gethostname()}:{os.getpid()}")


# --- the cluster -------------------------------------------------------------------------------
class Engine:
    """A Dask client: a LocalCluster of single-threaded worker processes, or a running cluster.

    Parameters
    ----------
    scheduler : str or None
        Address of a running scheduler (``tcp://HOST:PORT``); None starts a LocalCluster.
    workers : int or None
        LocalCluster only: worker processes (default: the number of CPUs). pythonfmu FMUs share
        one interpreter per process, so each worker has one thread.
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None):
        if workers is not None and workers < 1:
            raise ClusterError(f"--workers {workers}: it must be >= 1")
        if scheduler is not None and workers is not None:
            raise ClusterError("--workers applies to the local cluster only; a running cluster "
                             "(--scheduler) has the workers it was started with")
        self.scheduler, self.workers = scheduler, workers
        self.client = self.cluster = None
        self._scattered: dict = {}

    def __enter__(self) -> "Engine":
        from distributed import Client, LocalCluster
        if not logging.getLogger("orchestrator").isEnabledFor(logging.INFO):
            logging.getLogger("distributed").setLevel(logging.ERROR)  # unless --verbose
        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout="20s")
            except (OSError, TimeoutError, ValueError) as exc:  # ValueError: not an address
                raise ClusterError(f"cannot connect to the Dask scheduler at '{self.scheduler}': "
                                 f"{exc}") from None
        else:
            n = self.workers or os.cpu_count() or 1
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=":0", silence_logs=logging.ERROR,
                                        scheduler_kwargs={"dashboard": False})
            self.client = Client(self.cluster)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the client, and the LocalCluster when this engine started it."""
        for thing in (self.client, self.cluster):
            if thing is not None:
                try:
                    thing.close()
                except Exception:  # closing a half-dead cluster must not hide the real error
                    logger.debug("closing %r failed", thing, exc_info=True)
        self.client = self.cluster = None

    @property
    def n_workers(self) -> int:
        """Workers connected now."""
        return len(self.client.scheduler_info().get("workers", {}))

    def wait_for_workers(self, timeout: float = 60.0) -> None:
        """Block until a worker is there (a running cluster may still be starting)."""
        try:
            self.client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise ClusterError(f"no Dask worker connected to '{self.scheduler}' within "
                             f"{timeout:g} s") from None

    def blobs(self, files: dict) -> dict:
        """sha256 -> future of the bytes on every worker (each file sent once per engine)."""
        missing = {d: p for d, p in files.items() if d not in self._scattered}
        if missing:
            data = {d: Path(p).read_bytes() for d, p in missing.items()}
            futures = self.client.scatter(data, broadcast=True, hash=False)
            self._scattered.update(futures)
        return {d: self._scattered[d] for d in files}

    def submit(self, fn, *args, key: str | None = None):
        """Submit one call; ``pure=False`` so that a rerun really runs."""
        kwargs = {"pure": False}
        if key is not None:
            kwargs["key"] = key
        return self.client.submit(fn, *args, **kwargs)

    def gather_as_completed(self, futures: dict, on_result) -> list:
        """Call ``on_result(tag, value)`` for each future as it finishes.

        ``futures`` maps future -> tag. A future whose task could not run (its worker died more
        often than the scheduler allows, or it was cancelled) gives ``on_result(tag, exc)``
        with the exception. Returns the tags that never finished (only on KeyboardInterrupt,
        which is re-raised after cancelling them).
        """
        from distributed import as_completed
        pending = dict(futures)
        try:
            for fut in as_completed(list(futures)):
                tag = pending.pop(fut)
                try:
                    value = fut.result()
                except BaseException as exc:  # KilledWorker, CancelledError, comm errors
                    if isinstance(exc, KeyboardInterrupt):
                        raise
                    value = exc
                on_result(tag, value)
        except KeyboardInterrupt:
            self.client.cancel(list(pending))
            raise
        return list(pending.values())


def engine_context(engine: "Engine | None", scheduler: str | None, workers: int | None):
    """``engine`` as it is (the caller closes it), or a new :class:`Engine` to use in a
    ``with`` statement."""
    return contextlib.nullcontext(engine) if engine is not None else Engine(scheduler, workers)


# --- the client side ---------------------------------------------------------------------------
def _other_study(out_dir: Path, plan: Plan, study: Study) -> str | None:
    """Why the samples.csv in ``out_dir`` is not this study's (None when it is, or there is
    none), for the error; touches nothing."""
    meta_path = out_dir / "study.json"
    csv_path = out_dir / "samples.csv"
    if not csv_path.is_file():
        return None
    if not meta_path.is_file():
        return (f"{csv_path} exists but {meta_path.name} does not: it was not written by "
                "'cdpr-cosim study'")
    try:
        old = json.loads(meta_path.read_text())
    except ValueError as exc:
        return f"{meta_path}: not valid JSON ({exc})"
    if old.get("fingerprint") == plan.fingerprint:
        return None
    diff = []
    op = old.get("parts", {})
    if op.get("study") != plan.parts["study"]:
        diff.append("the study definition (name, seed, [simulation] or [[vary]])")
    for key, label in (("scenarios", "scenario file"), ("fmus", "FMUs of scenario")):
        for name in set(op.get(key, {})) | set(plan.parts[key]):
            if op.get(key, {}).get(name) != plan.parts[key].get(name):
                diff.append(f"{label} '{name}'")
    return (f"{csv_path} belongs to another study (study '{old.get('name')}' from "
            f"{old.get('study_file')}, seed {old.get('seed')}); this one differs in "
            f"{', '.join(sorted(diff)) or 'its fingerprint'}")


def _check_fingerprint(out_dir: Path, plan: Plan, study: Study) -> None:
    """Refuse the samples of another study in ``out_dir``; write study.json when there are none."""
    other = _other_study(out_dir, plan, study)
    if other:
        raise StudyError(f"{other}; use another --out folder, or --overwrite to start over")
    if not (out_dir / "samples.csv").is_file():
        record = {"fingerprint": plan.fingerprint, "study_file": study.source, "name": study.name,
                  "seed": study.seed, "parts": plan.parts, "columns": plan.columns}
        (out_dir / "study.json").write_text(json.dumps(record, indent=2) + "\n")


class _Progress:
    """samples.csv, the progress bar and the counts of one invocation: the sink of the rows."""

    def __init__(self, csv_path: Path, plan: Plan, todo: int, progress: bool, label: str):
        from tqdm import tqdm
        self.log = SampleLog(csv_path, plan.columns)
        total = len(plan.tasks)
        self.bar = tqdm(total=total, initial=total - todo, desc=label, unit="run",
                        dynamic_ncols=True, disable=None if progress else True)
        self.failed = self.lost = 0
        self.workers = None

    def __call__(self, task: Task, value) -> None:
        """Record the row of a finished task, or a lost one (``value`` an exception)."""
        if isinstance(value, BaseException):
            value = SampleRow(task.sample, task.scenario, "lost", task.values, error=" ".join(
                f"the run was lost on the cluster: {type(value).__name__}: {value}".split()))
        self.log.append(value)
        self.failed += value.status == "failed"
        self.lost += value.status == "lost"
        self.bar.update(1)
        self.bar.set_postfix(failed=self.failed, lost=self.lost, refresh=False)

    def close(self) -> None:
        self.bar.close()
        self.log.close()


def _missing(plan: Plan, csv_path: Path) -> list:
    """The tasks without a final row in samples.csv."""
    done = {k for k, r in read_rows(csv_path).items() if r.status in FINAL}
    return [t for t in plan.tasks if t.key not in done]


def _run_tasks(plan: Plan, todo: list, engine, sink: _Progress) -> bool:
    """Run ``todo`` on ``engine`` (open; None when there is no task) into ``sink``, and close
    the sink; True when interrupted."""
    try:
        if todo:
            sink.workers = engine.n_workers
            blobs = engine.blobs(plan.files)
            futures = {}
            for t in todo:
                needed = {ref.digest: blobs[ref.digest] for ref in t.fmus.values()}
                key = f"cdpr-sample-{plan.fingerprint[:10]}-{t.scenario}-{t.sample}-{time.time_ns()}"
                futures[engine.submit(run_sample, t, needed, fmu_messages_wanted(), key=key)] = t
            engine.gather_as_completed(futures, sink)
    except KeyboardInterrupt:
        return True
    finally:
        sink.close()
    return False


def run_study(study: Study, out_dir, fmu_dir="fmus", scheduler: str | None = None,
              workers: int | None = None, samples: int | None = None, progress: bool = True,
              engine: Engine | None = None, keep_results: bool = False,
              overwrite: bool = False) -> dict:
    """Run every missing sample of every scenario; write samples.csv, summary, table, figures.

    Parameters
    ----------
    study : Study
        The study.
    out_dir : path
        Output folder; a samples.csv of the same study there is resumed.
    fmu_dir : path
        Our FMUs (built when missing or stale).
    scheduler, workers : see :class:`Engine`; ``engine``: one already open (then not used).
    samples : int or None
        Random draws per grid point instead of the file's.
    keep_results : bool
        Also write each sample's series to ``DIR/results/<scenario>/sample-<k>.csv``
        (written by the worker: ``DIR`` must be on a file system the workers share).
    overwrite : bool
        Claim ``out_dir`` even when it holds another command's results
        (:func:`~..outputs.claim_output`), and start over (empty it:
        :func:`~..outputs.start_over`) when it holds another study's samples; it is claimed
        once the study, the FMUs and the cluster are checked.

    Returns
    -------
    dict
        The content of summary.json.

    Raises
    ------
    StudyInterrupted
        When interrupted (Ctrl-C, SIGTERM) or when samples were lost; the summary is written
        from what finished, and the message says how many are missing.
    """
    from ..reproduce import ensure_fmus
    from .report import write_report
    started = time.perf_counter()
    study = study.with_samples(samples) if samples is not None else study
    out_dir = Path(out_dir)
    ensure_fmus(fmu_dir)
    plan = plan_study(study, fmu_dir, results_dir=out_dir / "results" if keep_results else None)
    study = plan.study  # its [*] expanded for the FMUs
    planned = time.perf_counter()
    csv_path = out_dir / "samples.csv"
    inputs = [study.source, *plan.scenarios.values(), *plan.files.values()]  # --overwrite keeps them
    check_output(out_dir, "study", overwrite, inputs=inputs)
    resumed = folder_owner(out_dir) == "study" and csv_path.is_file()
    other = _other_study(out_dir, plan, study) if resumed else None
    if other:  # refused at once, not once the cluster is up
        if not overwrite:
            _check_fingerprint(out_dir, plan, study)
        check_start_over(out_dir, other, inputs)
    todo = _missing(plan, csv_path) if resumed and not other else list(plan.tasks)
    context = engine_context(engine, scheduler, workers) if todo else contextlib.nullcontext()
    with context as open_engine:
        if open_engine is not None:
            open_engine.wait_for_workers()  # the cluster is there: now the folder
        claim_output(out_dir, "study", overwrite, inputs=inputs)
        if other:  # --overwrite: the samples of another study go, with all the folder holds
            start_over(out_dir, "study", other, inputs)
        _check_fingerprint(out_dir, plan, study)
        todo = _missing(plan, csv_path)
        sink = _Progress(csv_path, plan, len(todo), progress, study.name)
        interrupted = _run_tasks(plan, todo, open_engine, sink)
    ran = time.perf_counter()
    summary = write_report(study, plan, read_rows(csv_path), out_dir, wall_time_s=ran - started,
                           workers=sink.workers, scheduler=scheduler,
                           timings={"plan_s": planned - started, "run_s": ran - planned})
    missing = summary["study"]["n_missing"]
    if interrupted or missing:
        why = "interrupted" if interrupted else f"{sink.lost} runs were lost on the cluster"
        raise StudyInterrupted(f"{out_dir}: study '{study.name}' stopped ({why}) with {missing} of "
                               f"{len(plan.tasks)} runs missing; what finished is in {csv_path}; "
                               "run the same command again to run only the missing ones")
    return summary
