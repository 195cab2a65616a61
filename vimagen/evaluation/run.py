"""A whole evaluation: a plan of units (task, partition, seed block), run in worker processes, one shard each.

Seeds and budgets follow LLaRA's evaluation: episode k of a task uses seed 200000 + k in every partition, over the
partition's task list, at most 8 steps. The output directory holds `eval.json` (the options; "complete" once every
shard is there), the shards, and `summary.json` / `summary.md`. A shard is complete or absent, so the same command
again runs only the missing units (eval.json records each shard's size and SHA-256: a shard that no longer matches
is evaluated again); other options are refused. Each worker builds its own policy from the spec
(one model per worker) and its own PyBullet world. The units run here, on local worker processes, or as Ray tasks
(one unit of seeds each, through generate's `ray_map`); all three give the same records. A worker whose first
requests all fail to reach the policy's server (`ServerWatch`) stops the run with one line instead of recording a
table of zeros.
"""
from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import closing, nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path

import pyarrow.parquet as pq

from converters.formats import D_INBC
from detectors import NoiseSpec, parse_noise
from vimagen import GENERATOR_VERSION
from vimagen.evaluation.loop import DEFAULT_MAX_STEPS, EvalOptions, evaluate_episode
from vimagen.evaluation.records import SUMMARY_COLUMNS, EvalShardWriter
from vimagen.recorder import SHARD_PATTERN, file_sha256
from vimagen.sim.partitions import PARTITION_TASKS, PARTITIONS
from vimagen.writers import TEMP_GLOB, write_bytes_atomic, write_json_atomic

EVAL_SEED = 200_000
MAX_EPISODES = 100_000  # per task: far above any benchmark's, and a plan that fits in memory
UNIT_SIZE = 5
EVAL_META = "eval.json"
KIND = "evaluation"


class EvalError(ValueError):
    """A mistake in an evaluation's input or options, or an output that is not ours: one line."""


def as_recorded(config: dict) -> dict:
    """A stored evaluation config with the options added since it was written filled in as that run had them:
    `record` "full", since evaluations made before --record recorded everything."""
    return {"record": "full", **config}


@dataclass(frozen=True)
class EvalConfig:
    """Everything that decides an evaluation's records (worker counts, timeouts and retries do not)."""

    policy: str
    partitions: tuple[str, ...]
    episodes: int
    tasks: tuple[str, ...] | None = None  # None: each partition's whole task list
    model: str | None = None
    format: str = D_INBC
    max_steps: int = DEFAULT_MAX_STEPS
    on_parse_error: str = "fail"
    noise: NoiseSpec = NoiseSpec()  # parsed at the command line; written to JSON as `noise` and `noise_on` text
    image_order: str = "collection"
    max_history: int = 4
    first_seed: int = EVAL_SEED
    version: str = GENERATOR_VERSION
    max_tokens: int | None = None  # openai / litevlp: the answer's token limit (None: the policy's own)
    system_prompt: str = ""  # openai: a system message before every request ("" : none, as LLaRA trains)
    record: str = "policy"  # what a row holds: the front views the policy saw, or "full" (loop.RECORDS)

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise EvalError(f"--episodes must be at least 1 (got {self.episodes})")
        if self.episodes > MAX_EPISODES:
            raise EvalError(f"--episodes must be at most {MAX_EPISODES} per task (got {self.episodes})")
        if self.max_tokens is not None and self.max_tokens < 1:
            raise EvalError(f"--max-tokens must be at least 1 (got {self.max_tokens})")
        if not 0 <= self.first_seed <= 2**31 - 1 - self.episodes:
            raise EvalError(f"--first-seed must be between 0 and {2**31 - 1 - self.episodes} (got {self.first_seed})")
        if not self.partitions:
            raise EvalError("--partitions is empty; give a comma list of L1, L2, L3, L4 (or train)")
        for p in self.partitions:
            if p not in PARTITIONS:
                raise EvalError(f"unknown partition {p!r}; choose from {', '.join(PARTITIONS)}")
        try:
            self.options()
        except ValueError as err:
            raise EvalError(str(err)) from None
        self.task_lists()

    def options(self) -> EvalOptions:
        return EvalOptions(self.format, self.max_steps, self.on_parse_error, self.noise, self.image_order,
                           self.max_history, self.record)

    def task_lists(self) -> dict[str, tuple[str, ...]]:
        """The tasks evaluated in each partition. Raises EvalError for an unknown task or a partition left empty."""
        from vimagen.sim.tasks import TASKS

        if self.tasks is not None:
            for t in self.tasks:
                if t not in TASKS:
                    raise EvalError(f"unknown task {t!r}; run `vimagen tasks` to list the {len(TASKS)} tasks")
        lists = {}
        for p in self.partitions:
            names = tuple(t for t in PARTITION_TASKS[p] if t in TASKS and (self.tasks is None or t in self.tasks))
            if not names:
                raise EvalError(f"partition {p} has none of the tasks {', '.join(self.tasks or ())}; it defines "
                                f"{', '.join(PARTITION_TASKS[p])}: drop it from --partitions or change --tasks")
            lists[p] = names
        return lists

    def to_dict(self) -> dict:
        d = asdict(self)
        d["partitions"] = list(self.partitions)
        d["noise"], d["noise_on"] = self.noise.text(), list(self.noise.on)
        d["tasks"] = None if self.tasks is None else list(self.tasks)
        for key, default in (("max_tokens", None), ("system_prompt", "")):  # added later: absent when unused, so
            if d[key] == default:                                            # older evaluations still resume
                del d[key]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> EvalConfig:
        d = as_recorded(d)
        d["partitions"] = tuple(d["partitions"])
        d["noise"] = parse_noise(d["noise"], ",".join(d.pop("noise_on")))
        d["tasks"] = None if d["tasks"] is None else tuple(d["tasks"])
        return cls(**d)


@dataclass(frozen=True)
class EvalUnit:
    task: str
    partition: str
    unit: int
    seeds: tuple[int, ...]

    @property
    def shard_name(self) -> str:
        return SHARD_PATTERN.format(task=self.task, partition=self.partition, unit=self.unit)


def plan(config: EvalConfig, unit_size: int = UNIT_SIZE) -> list[EvalUnit]:
    """Units in round-robin over the tasks, so every task advances together."""
    units = []
    for partition, tasks in config.task_lists().items():
        for task in tasks:
            for u, start in enumerate(range(0, config.episodes, unit_size)):
                seeds = tuple(config.first_seed + k for k in range(start, min(config.episodes, start + unit_size)))
                units.append(EvalUnit(task, partition, u, seeds))
    return sorted(units, key=lambda u: u.unit)


FIRST_TRIES = 2  # episodes a worker plays before it concludes that the server it never reached is down


class ServerWatch:
    """Stops a worker whose first episodes all ended because the policy's server could not be reached (it is down,
    or died after the check at the start): that is no evaluation, and resuming later keeps what was done."""

    def __init__(self, tries: int = FIRST_TRIES):
        self.tries, self.unreachable, self.answered = tries, 0, False

    def see(self, result) -> None:
        if self.answered or result.answered or not result.unreachable:
            self.answered = True  # the server answered once, or the policy failed in another way: keep going
            return
        self.unreachable += 1
        if self.unreachable >= self.tries:
            from vimagen.evaluation.policies import PolicyUnreachable

            why = (result.failure or "").removeprefix("policy error: ")
            raise PolicyUnreachable(f"the policy's server is not answering: the first {self.unreachable} episodes "
                                    f"all failed to reach it ({why}); start it (or fix --policy) and run the same "
                                    "command again to resume")


@dataclass
class UnitDone:
    unit: EvalUnit
    episodes: int
    successes: int
    seconds: float
    policy_seconds: float
    steps: int


# ------------------------------------------------------------------------------------------------ workers
_WORKER: dict = {}


class RunFailed(EvalError):
    """The run could not go on (a worker died, Ray could not start or a Ray task failed): finished shards are kept."""


class WorkerDied(RunFailed):
    """A worker process ended without finishing its unit (the policy called os._exit, the simulator crashed)."""


def share_cores(workers: int) -> None:
    """Give this worker process its share of the cores for a model policy's math: torch (and OpenMP) start one
    thread per core in every process, and `workers` processes spinning that many threads each on the same cores
    run a small model 60x slower than one thread each (measured: 64 generated tokens 13 s against 0.2 s). An
    OMP_NUM_THREADS the user set is kept."""
    import sys

    if "OMP_NUM_THREADS" in os.environ:
        return
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    threads = max(1, cores // max(workers, 1))
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, str(threads))  # read by torch and the BLAS libraries when they load
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)


def _worker_init(events, parent: int, workers: int = 1) -> None:
    """Ctrl-C is the parent's to handle (it stops the workers), a worker dies with its parent, and it takes its
    share of the cores (share_cores)."""
    from vimagen.generation.workers import _die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(parent)
    share_cores(workers)
    _WORKER["events"] = events  # each finished episode's success goes to the parent's progress display


def _run_pool(todo: list[EvalUnit], out: Path, config: EvalConfig, workers: int, policy_options: dict,
              done: Callable[[UnitDone], None], on_episode: Callable[[bool], None] | None) -> None:
    """The units on `workers` spawned processes; on any stop (Ctrl-C, SIGTERM, an error, a dead worker) the
    workers are ended at once and their temporary shards removed, so the output holds finished shards only."""
    jobs = [(u, out, config, config.policy, policy_options) for u in todo]
    context = multiprocessing.get_context("spawn")
    events = context.Queue() if on_episode is not None else None

    def drain(wait_s: float = 0.0) -> None:
        while events is not None:
            try:
                on_episode(events.get(timeout=wait_s) if wait_s else events.get_nowait())
            except queue.Empty:
                return

    main = threading.current_thread() is threading.main_thread()
    # Children spawned while SIGINT is ignored start with it ignored: no worker prints a KeyboardInterrupt
    # traceback while it is still importing (its initializer ignores it too, for good).
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    # A process pool that notices a dead worker (BrokenProcessPool) instead of waiting for it.
    size = min(workers, len(todo))
    pool = ProcessPoolExecutor(size, mp_context=context, initializer=_worker_init,
                               initargs=(events, os.getpid(), size))
    try:
        try:
            futures = [pool.submit(_pool_unit, job) for job in jobs]  # spawns the workers
        finally:
            if main:
                signal.signal(signal.SIGINT, previous)
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            drain()
            for future in finished:
                done(future.result())
        drain(0.2)  # the last episodes' events may still be in the pipe
    except BrokenProcessPool:
        _stop(pool, out)
        raise WorkerDied(f"a worker process died while evaluating (the policy or the simulator ended it, e.g. "
                         f"os._exit or a crash); finished shards are kept in {out}: fix the cause and run the "
                         "same command again to resume") from None
    except BaseException:
        _stop(pool, out)
        raise
    pool.shutdown()


def _stop(pool: ProcessPoolExecutor, out: Path) -> None:
    """End the pool's workers now and remove the temporary shards they leave (the output's lock is held: no other
    run owns them)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)  # shutdown forgets it
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(5)
    # A broken pool's manager thread closes its wake-up pipe while it cleans up; the interpreter's exit hook writes
    # to that pipe unlocked, and a write that meets the closing prints "OSError: handle is closed" and a traceback
    # after our one-line error (shown by widening the race with sleeps). Once the thread has ended, the hook finds
    # the pipe closed and writes nothing.
    if manager is not None:
        manager.join(10)
    for tmp in out.glob(TEMP_GLOB):
        tmp.unlink(missing_ok=True)


def _worker_policy(spec: str, policy_options: dict):
    """This process's world and policy, built on its first unit and kept for the next ones (a Ray worker may serve
    several evaluations of one session: another policy replaces the one it had)."""
    key = (spec, repr(sorted(policy_options.items())))
    if _WORKER.get("key") != key:
        from multiprocessing import util

        from vimagen.evaluation.policies import load_policy
        from vimagen.sim.world import World

        if "policy" in _WORKER:
            _WORKER.pop("finalize")()  # the policy before: its model or client goes
        _WORKER["watch"] = ServerWatch()
        if "world" not in _WORKER:
            _WORKER["world"] = World()
        _WORKER["policy"] = load_policy(spec, **policy_options)
        _WORKER["key"] = key
        close = getattr(_WORKER["policy"], "close", None)
        _WORKER["finalize"] = util.Finalize(None, close or (lambda: None), exitpriority=10)
    return _WORKER["world"], _WORKER["policy"]


def run_unit(unit: EvalUnit, out_dir: Path, config: EvalConfig, world, policy,
             watch: ServerWatch | None = None, on_episode: Callable[[bool], None] | None = None) -> UnitDone:
    """Evaluate one unit's seeds into its shard (none when `watch` stops the run: the shard is left absent)."""
    from vimagen.generation.job import drive

    return drive(iter_unit(unit, out_dir, config, world, policy, watch), on_episode)


def iter_unit(unit: EvalUnit, out_dir: Path, config: EvalConfig, world, policy,
              watch: ServerWatch | None = None):
    """run_unit as a generator: yields each episode's success as it finishes, returns the UnitDone."""
    options, record_config = config.options(), config.to_dict()
    t0, spent, successes, steps = time.perf_counter(), 0.0, 0, 0
    with EvalShardWriter(out_dir / unit.shard_name, record_config) as shard:
        for seed in unit.seeds:
            result = evaluate_episode(world, unit.task, unit.partition, seed, policy, options)
            if watch is not None:
                watch.see(result)
            shard.write(result)
            yield bool(result.success)
            spent += result.policy_seconds
            successes += result.success
            steps += len(result.steps)
    return UnitDone(unit, len(unit.seeds), successes, time.perf_counter() - t0, spent, steps)


def _ray_unit(unit: EvalUnit, config: EvalConfig, policy_options: dict):
    """One unit as a Ray task (a generator: each episode's success, then (UnitDone, the shard's bytes)). The shard
    is written in a local temporary directory and its bytes go back to the driver, which writes it into the output
    (the output is on the driver's machine whatever the cluster's disks)."""
    import tempfile

    world, policy = _worker_policy(config.policy, policy_options)
    with tempfile.TemporaryDirectory(prefix="vimagen-eval-") as tmp:
        result = yield from iter_unit(unit, Path(tmp), config, world, policy, _WORKER["watch"])
        return result, (Path(tmp) / unit.shard_name).read_bytes()


def backend_session(backend: str, address: str | None, workers: int):
    """The block's Ray (`backend` "ray": the cluster at `address` or a local Ray of `workers` CPUs; one for all of a
    sweep's cells), nothing for "local". Raises RunFailed when Ray cannot start or join."""
    if backend != "ray":
        return nullcontext()
    from vimagen.generation.backends import ray_session

    return ray_session(address, workers, error=RunFailed)


def _run_ray(todo: list[EvalUnit], out: Path, config: EvalConfig, workers: int, address: str | None,
             policy_options: dict, done: Callable[[UnitDone], None],
             on_episode: Callable[[bool], None] | None) -> None:
    """The units as Ray tasks, one unit of seeds each (generate's `ray_map`); each finished shard is written into
    `out` by this process as it comes back; on any stop the tasks still running are cancelled."""
    from vimagen.evaluation.policies import PolicyError
    from vimagen.generation.backends import TaskDone, TaskFailed, ray_map

    with backend_session("ray", address, workers), \
            closing(ray_map(_ray_unit, todo, config, policy_options)) as events:
        try:
            for event in events:
                if isinstance(event, TaskDone):
                    result, data = event.value
                    write_bytes_atomic(out / event.item.shard_name, data, fsync=True)
                    done(result)
                elif on_episode is not None:
                    on_episode(event)
        except TaskFailed as err:
            if isinstance(err.cause, (EvalError, PolicyError)):
                raise err.cause from None
            raise RunFailed(f"the ray task for {err.item.shard_name} failed ({err}); finished shards are kept in "
                            f"{out}: fix the cause and run the same command again to resume") from None


def _pool_unit(args) -> UnitDone:
    unit, out_dir, config, spec, policy_options = args
    world, policy = _worker_policy(spec, policy_options)
    events = _WORKER.get("events")
    return run_unit(unit, out_dir, config, world, policy, _WORKER["watch"], None if events is None else events.put)


# ------------------------------------------------------------------------------------------------ output
def prepare_output(out: Path, config: EvalConfig) -> dict:
    """Check `out` (absent, empty, or an evaluation with the same options) and write its first eval.json."""
    meta_path = out / EVAL_META
    if out.exists() and not out.is_dir():
        raise EvalError(f"--out {out} is a file; give a directory")
    if out.is_dir() and any(out.iterdir()):
        import json

        try:
            meta = json.loads(meta_path.read_text())
        except (FileNotFoundError, ValueError):
            raise EvalError(f"output {out} already exists and is not an evaluation; choose another --out") from None
        if meta.get("kind") != KIND:
            raise EvalError(f"output {out} already exists and is not an evaluation; choose another --out")
        stored = as_recorded(meta.get("config") or {})
        if stored != config.to_dict():
            from vimagen.generation.manifest import differences

            why = "; ".join(differences(stored, config.to_dict()))
            raise EvalError(f"output {out} holds an evaluation with other options ({why}); resume it with its own "
                            "command, choose another --out, or remove it")
        for tmp in out.glob(TEMP_GLOB):
            tmp.unlink()
        return meta
    out.mkdir(parents=True, exist_ok=True)
    meta = {"kind": KIND, "config": config.to_dict(), "complete": False, "outputs": {}}  # outputs: shard hashes
    write_json_atomic(meta_path, meta)
    return meta


def shard_intact(path: Path, record) -> bool:
    """Whether the shard at `path` is the file eval.json recorded (size, then SHA-256)."""
    return (isinstance(record, dict) and path.is_file() and not path.is_symlink()
            and path.stat().st_size == record.get("bytes") and file_sha256(path) == record.get("sha256"))


def finished(out: Path, config: EvalConfig, units: list[EvalUnit]) -> bool:
    """Whether `out` holds this very evaluation with every unit's shard as recorded: nothing is left to evaluate.
    Reads only (a policy need not be loaded for it); prepare_output and units_to_run then find the same."""
    import json

    try:
        meta = json.loads((out / EVAL_META).read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(meta, dict) or meta.get("kind") != KIND or not isinstance(meta.get("outputs"), dict):
        return False
    if as_recorded(meta.get("config") or {}) != config.to_dict():
        return False
    return all(shard_intact(out / u.shard_name, meta["outputs"].get(u.shard_name)) for u in units)


def units_to_run(out: Path, units: list[EvalUnit], meta: dict) -> list[EvalUnit]:
    """The units whose shard is missing or no longer the file eval.json recorded (size, SHA-256); such a shard, and
    one renamed into place just before a kill and never recorded, is removed to be evaluated again. An evaluation
    recorded before shards had hashes keeps every shard that reads as Parquet (and records it now)."""
    legacy = "outputs" not in meta
    outputs = meta.setdefault("outputs", {})
    todo = []
    for u in units:
        path, record = out / u.shard_name, outputs.get(u.shard_name)
        if path.is_file() and not path.is_symlink():
            if legacy:
                try:
                    pq.ParquetFile(path).metadata
                    outputs[path.name] = {"bytes": path.stat().st_size, "sha256": file_sha256(path)}
                    continue
                except Exception:  # noqa: BLE001 - any unreadable shard is evaluated again
                    pass
            elif shard_intact(path, record):
                continue
        outputs.pop(u.shard_name, None)
        if path.is_symlink() or path.is_file():
            path.unlink()
        todo.append(u)
    return todo


def read_rows(out: Path, units: list[EvalUnit], columns: list[str] = SUMMARY_COLUMNS) -> list[dict]:
    """The `columns` (by default the summary's) of every episode of the units' shards."""
    rows = []
    for u in units:
        rows += pq.ParquetFile(out / u.shard_name).read(columns=columns).to_pylist()
    return rows


@dataclass
class EvalRun:
    out: Path
    config: EvalConfig
    rows: list[dict]
    seconds: float = 0.0
    policy_seconds: float = 0.0
    steps: int = 0
    already_complete: bool = False
    done: list[UnitDone] = field(default_factory=list)


def run_eval(out: str | Path, config: EvalConfig, workers: int = 1, policy_options: dict | None = None,
             on_start: Callable[[int, int], None] | None = None,
             on_unit: Callable[[UnitDone], None] | None = None, unit_size: int = UNIT_SIZE,
             on_episode: Callable[[bool], None] | None = None, backend: str = "local",
             ray_address: str | None = None) -> EvalRun:
    """Evaluate (or finish evaluating) `config` into `out`; write summary.json and summary.md; return the rows.

    `policy_options` go to the policy factory (model, seed, timeout, retries, ...); `on_episode(success)` is called
    for every episode as it finishes, `on_unit` for every shard. `backend` "local" runs the units here or on
    `workers` processes, "ray" as Ray tasks (on `ray_address`, else a local Ray of `workers` CPUs); the records are
    the same. Raises EvalError for unusable input or output (RunFailed when the run cannot go on), PolicyError when
    the policy cannot be built."""
    from vimagen.evaluation.policies import check_policy, load_policy, registered, split_spec
    from vimagen.generation.lock import locked

    out = Path(out)
    policy_options = _factory_options(config, policy_options)
    units = plan(config, unit_size)
    check_policy(config.policy, **policy_options)  # before any output: a bad policy leaves nothing
    # A `module:callable` policy is the user's code: it runs in a spawned worker even with one, so an os._exit or a
    # crash in it is a one-line error with the temporaries removed, not a silent end of this process.
    here = backend == "local" and split_spec(config.policy)[0] in registered()
    policy = None
    if here and workers <= 1 and not finished(out, config, units):  # a finished run loads no model
        policy = load_policy(config.policy, **policy_options)  # before any output: a bad checkpoint leaves nothing
    if out.exists() and not out.is_dir():
        raise EvalError(f"--out {out} is a file; give a directory")
    out.mkdir(parents=True, exist_ok=True)
    with locked(out):
        meta = prepare_output(out, config)
        todo = units_to_run(out, units, meta)
        run = EvalRun(out, config, [], already_complete=not todo)
        if on_start is not None:
            on_start(sum(len(u.seeds) for u in units), sum(len(u.seeds) for u in units if u not in todo))
        t0 = time.perf_counter()

        def done(result: UnitDone) -> None:
            path = out / result.unit.shard_name
            meta["outputs"][path.name] = {"bytes": path.stat().st_size, "sha256": file_sha256(path)}
            write_json_atomic(out / EVAL_META, meta)
            run.done.append(result)
            run.policy_seconds += result.policy_seconds
            run.steps += result.steps
            if on_unit is not None:
                on_unit(result)

        try:
            if todo and backend == "ray":
                _run_ray(todo, out, config, workers, ray_address, policy_options, done, on_episode)
            elif todo and (workers <= 1 or len(todo) == 1) and here:
                policy = policy or load_policy(config.policy, **policy_options)
                _run_here(todo, out, config, policy, done, on_episode)
            elif todo:
                _run_pool(todo, out, config, workers, policy_options, done, on_episode)
        finally:
            close = getattr(policy, "close", None)
            if close is not None:
                close()
        run.seconds = time.perf_counter() - t0
        _finish(out, units, meta, run)
    return run


def _factory_options(config: EvalConfig, given: dict | None) -> dict:
    """What the policy factory gets: the caller's options, the served model, and the config's answer limits."""
    options = {"model": config.model, **(given or {})}
    for key in ("max_tokens", "system_prompt"):
        if getattr(config, key):
            options[key] = getattr(config, key)
    return options


def _run_here(todo: list[EvalUnit], out: Path, config: EvalConfig, policy, done: Callable[[UnitDone], None],
              on_episode: Callable[[bool], None] | None) -> None:
    """The units one after another in this process, with one world."""
    from vimagen.sim.world import World

    world, watch = World(), ServerWatch()
    try:
        for unit in todo:
            done(run_unit(unit, out, config, world, policy, watch, on_episode))
    finally:
        world.close()


def _finish(out: Path, units: list[EvalUnit], meta: dict, run: EvalRun) -> None:
    """Every unit done: the rows read back, summary.json and summary.md, and eval.json marked complete."""
    from vimagen.evaluation.summary import summarise, write_summary

    run.rows = read_rows(out, units)
    write_summary(out, summarise(run.rows, run.config))
    meta.update({"complete": True, "shards": [u.shard_name for u in units], "episodes": len(run.rows),
                 "seconds": round(meta.get("seconds", 0.0) + run.seconds, 3)})
    write_json_atomic(out / EVAL_META, meta)
