"""The Optuna study of `spatialpend tune`: a journal file in the run folder, trials asked and told by workers.

- Storage: Optuna's journal file (JournalFileBackend), one study per controller, named after it. Its writes
  are locked by an OS lock on ``study.journal.lock`` (fcntl.flock: released when its holder dies, where
  Optuna's own lock files outlive a SIGKILL by their 30 s grace period). A killed write leaves at most an
  unfinished last line, cut off when the study is next opened (repair_journal).
- Trials: the first is the configured design (enqueued when the study is made); then each worker asks for
  one under the same lock, after counting the trials finished or running, so W workers on one study finish
  exactly the number asked between them. A trial is finished when told complete or failed (a design that
  cannot be made, a score that is not a number); a trial still running when its process was stopped is
  marked ``interrupted`` (failed, not counted) when the study is next opened, and its parameters are asked
  again, so ``--resume`` never runs a finished trial twice.
- Sampler: TPE (multivariate, a constant liar for the trials other workers are running), made afresh for
  each trial with a seed from the study's seed and the number of trials finished or running when it is
  asked (one more for each trial asked): with one worker, a study stopped and resumed suggests what it
  would have suggested.
- Workers: ``workers`` processes (spawned; each ignores Ctrl-C, which the command handles, and ends itself
  when the command's process is gone), or the calling process itself for one.
"""

from __future__ import annotations

import fcntl
import json
import multiprocessing
import os
import signal
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import optuna
from optuna.distributions import FloatDistribution
from optuna.storages import JournalStorage
from optuna.storages.journal import JournalFileBackend
from optuna.trial import FrozenTrial, TrialState

from ...config import ConfigError
from ...control import Tunable

JOURNAL = "study.journal"
INTERRUPTED = "interrupted"          # user attribute of a trial whose process stopped before it was told
MAX_JOURNAL_BYTES = 1 << 30          # a study of 1e5 trials of 20 parameters takes some 200 MiB
STARTUP_TRIALS = 10                  # random trials before TPE models the scores (Optuna's default)
PARENT_POLL_S = 0.2


class TrialOutcome(NamedTuple):
    """What scoring one trial gives back."""

    score: float | None               # the training score; None: the trial failed
    categories: dict[str, float]      # each category's score
    failure: str                      # why it failed ("" if it did not)
    seconds: float                    # spent in the scorecard (building its runs and simulating them)


Objective = Callable[[Mapping[str, float]], TrialOutcome]


class ProcessLock:
    """The journal's write lock (JournalFileBackend's lock_obj: acquire, release): an exclusive flock on a file
    beside it, re-entrant within a process (a worker holds it while it counts trials and asks for one, and
    asking writes to the journal)."""

    def __init__(self, path: str):
        self.path = path
        self._fd: int | None = None
        self._depth = 0
        self._pid = os.getpid()

    def acquire(self) -> bool:
        if self._pid != os.getpid():           # a copy in another process holds nothing of ours
            self._fd, self._depth, self._pid = None, 0, os.getpid()
        if self._depth == 0:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            fcntl.flock(fd, fcntl.LOCK_EX)
            self._fd = fd
        self._depth += 1
        return True

    def release(self) -> None:
        self._depth -= 1
        if self._depth == 0 and self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    __enter__ = acquire

    def __exit__(self, *exc) -> None:
        self.release()


def quiet_optuna() -> None:
    """Optuna's log lines and experimental-feature warnings off: the library never prints."""
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)


def check_journal(path: Path) -> None:
    """ConfigError (one line) unless ``path`` is missing, empty or an Optuna journal: every finished line a JSON
    operation, the first one making a study (an unfinished last line is a killed write: repair_journal)."""
    if not path.exists():
        return
    if not path.is_file() or path.is_symlink():
        raise ConfigError(f"{path}: is not a regular file; an Optuna journal is expected there")
    if path.stat().st_size > MAX_JOURNAL_BYTES:
        raise ConfigError(f"{path}: holds {path.stat().st_size / 2**20:.3g} MiB, more than a study of spatialpend "
                          f"writes ({MAX_JOURNAL_BYTES >> 20} MiB)")
    lines = path.read_bytes().split(b"\n")[:-1]
    for number, line in enumerate(lines, 1):
        try:
            operation = json.loads(line)
            valid = isinstance(operation, dict) and isinstance(operation.get("op_code"), int)
        except (ValueError, UnicodeDecodeError):
            valid = False
        if not valid or (number == 1 and operation["op_code"] != 0):
            raise ConfigError(f"{path}: not an Optuna study journal (line {number} is not one of its operations); "
                              "move it away or start afresh with --force")


def repair_journal(path: Path) -> None:
    """Cut an unfinished last line (a write killed half-way) off the journal; under the run folder's lock."""
    if not path.exists():
        return
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end < len(data):
        with open(path, "r+b") as stream:
            stream.truncate(end)


def open_storage(path: Path) -> tuple[JournalStorage, ProcessLock]:
    """The journal storage at ``path`` (made if missing) and its lock; ConfigError if Optuna cannot read it."""
    quiet_optuna()
    lock = ProcessLock(f"{path}.lock")
    try:
        return JournalStorage(JournalFileBackend(str(path), lock_obj=lock)), lock
    except Exception as exc:           # noqa: BLE001 (a file of the user's folder: any failure is one line)
        raise ConfigError(f"{path}: Optuna cannot read this journal ({type(exc).__name__}: {exc})".replace("\n", " ")) from None


def finished(trial: FrozenTrial) -> bool:
    """Told complete, or failed by its own design or score (not interrupted)."""
    return trial.state == TrialState.COMPLETE or (trial.state == TrialState.FAIL and not trial.user_attrs.get(INTERRUPTED))


def distributions(space: Sequence[Tunable]) -> dict[str, FloatDistribution]:
    return {t.name: FloatDistribution(t.low, t.high, log=t.log) for t in space}


def prepare(path: Path, name: str, first_trial: Mapping[str, float]) -> None:
    """Make the study ``name`` in the journal with the configured design as its first trial, or, if it is
    there, mark the trials a stopped process left running as interrupted and ask their parameters again."""
    storage, lock = open_storage(path)
    try:
        study = optuna.load_study(study_name=name, storage=storage)
    except KeyError:
        study = optuna.create_study(study_name=name, storage=storage, direction="maximize")
        study.enqueue_trial(dict(first_trial), user_attrs={"design": "configured"})
        return
    except Exception as exc:           # noqa: BLE001 (the journal is the user's file: one line)
        raise ConfigError(f"{path}: Optuna cannot read study {name!r} ({type(exc).__name__}: {exc})") from None
    with lock:
        for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            storage.set_trial_user_attr(trial._trial_id, INTERRUPTED, True)
            storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
            study.enqueue_trial(dict(trial.params), user_attrs={**trial.user_attrs, "retry_of": trial.number})


@dataclass(frozen=True)
class StudyPlan:
    """What a worker needs: the journal, the study, the space, how many trials to finish and by when."""

    journal: str
    name: str
    space: tuple[Tunable, ...]
    trials: int
    deadline: float | None            # time.time() after which no trial starts
    seed: int
    objective: Objective


def sampler_for(seed: int, taken: int) -> optuna.samplers.BaseSampler:
    """TPE seeded by the study's seed and the trials finished or running (module docstring)."""
    state = int(np.random.SeedSequence([seed, taken]).generate_state(1)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=state, multivariate=True, constant_liar=True,
                                          n_startup_trials=STARTUP_TRIALS)


def work(plan: StudyPlan, on_trial: Callable[[], None] | None = None) -> int:
    """Ask, score and tell trials until the study has ``plan.trials`` finished or running, or the deadline
    passes; the number this process ran."""
    storage, lock = open_storage(Path(plan.journal))
    study = optuna.load_study(study_name=plan.name, storage=storage)
    space = distributions(plan.space)
    ran = 0
    while True:
        with lock:
            trials = study.get_trials(deepcopy=False)
            taken = sum(finished(t) or t.state == TrialState.RUNNING for t in trials)
            if taken >= plan.trials or (plan.deadline is not None and time.time() >= plan.deadline):
                return ran
            study.sampler = sampler_for(plan.seed, taken)
            trial = study.ask(space)
        outcome = plan.objective(trial.params)
        for category, value in outcome.categories.items():
            trial.set_user_attr(f"score.{category}", value)
        trial.set_user_attr("scorecard_s", outcome.seconds)
        trial.set_user_attr("worker", os.getpid())
        if outcome.score is None:
            trial.set_user_attr("failure", outcome.failure)
            study.tell(trial, state=TrialState.FAIL)
        else:
            study.tell(trial, outcome.score)
        ran += 1
        if on_trial is not None:
            on_trial()


def _worker_setup(parent: int, threads: int) -> None:
    """A worker process: Ctrl-C is the command's to handle, it ends when the command's process is gone, and
    the compiled engine splits its batches over its share of the CPUs."""
    from ...sim import compiled_engine

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_end_with, args=(parent,), daemon=True).start()
    compiled_engine.set_threads(threads)
    quiet_optuna()


def _end_with(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def optimise(plan: StudyPlan, workers: int, progress: Callable[[list[FrozenTrial]], None] | None = None,
             poll_s: float = 0.5) -> None:
    """Run the study to ``plan.trials`` finished trials (or its deadline) on ``workers`` processes;
    ``progress(trials)`` after each trial (one worker) or every ``poll_s`` (several)."""
    storage, _ = open_storage(Path(plan.journal))
    study = optuna.load_study(study_name=plan.name, storage=storage)

    def report() -> None:
        if progress is not None:
            progress(study.get_trials(deepcopy=False))

    if workers == 1:
        work(plan, report)
        return
    from ...sim.compiled_engine import usable_cpus

    context = multiprocessing.get_context("spawn")
    with context.Pool(workers, initializer=_worker_setup, initargs=(os.getpid(), max(1, usable_cpus() // workers))) as pool:
        running = [pool.apply_async(work, (plan,)) for _ in range(workers)]
        while not all(r.ready() for r in running):
            time.sleep(poll_s)
            report()
        for result in running:
            result.get()               # a worker's exception is raised here
    report()


def trials_of(path: Path, name: str) -> list[FrozenTrial]:
    """Every trial of the study, in order."""
    storage, _ = open_storage(path)
    return optuna.load_study(study_name=name, storage=storage).get_trials(deepcopy=False)


def remove_lock(path: Path) -> None:
    """The journal's lock file, once no worker is left (a finished run folder holds none)."""
    Path(f"{path}.lock").unlink(missing_ok=True)


def importances(path: Path, name: str) -> dict[str, float]:
    """Each parameter's importance for the training score (Optuna's PED-ANOVA, on the complete trials), or
    {} when too few trials differ in score to tell."""
    storage, _ = open_storage(path)
    study = optuna.load_study(study_name=name, storage=storage)
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 2 or len({t.value for t in complete}) < 2:
        return {}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            found = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
    except (ValueError, RuntimeError, ZeroDivisionError):
        return {}
    return {key: float(value) for key, value in found.items()}
