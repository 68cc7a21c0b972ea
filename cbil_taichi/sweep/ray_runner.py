"""Run a sweep's trials on Ray Tune: the one module of the project that imports Ray.

Local by default: a Ray instance of the sweep's own (``address="local"``, its own short temporary folder,
dashboard off, a small object store), ended at the end by ``ray.shutdown`` and then by process id. Every
process of that instance inherits an environment marker written to ``<out>/ray_session.json``, so the
processes a killed sweep left (a ``kill -9`` of the driver leaves Ray's workers and agents running) are found
and ended by the next ``cbil sweep`` of the same folder (the file stays, marked ``ended``, once they are); ``ray stop`` is never used, as it ends every Ray
process of the user. With ``address`` the trials run on that cluster, whose nodes must see ``--out``.

Tune gets a fixed list of trial ids (``grid_search`` over them): the project expands the sweep itself
(sweep/spec.py). A trial's own checkpoint is the one in its folder (sweep/trial.py); a retried or resumed
trial continues from it, so Tune keeps no checkpoints of its own.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
import time
import uuid
from pathlib import Path

from ..errors import UserError
from .trial import FAILED, RESULT, STOPPED, run_trial, write_json

MARKER = "CBIL_SWEEP_SESSION"
SESSION_FILE = "ray_session.json"
INSTALL = "cbil sweep runs on Ray Tune, which is not installed: pip install 'cbil-taichi[sweep]' (or 'ray[tune]')"


def import_ray():
    """Ray and Ray Tune, or a UserError that says how to install them."""
    try:
        import ray
        from ray import tune
    except ImportError:
        raise UserError(INSTALL) from None
    return ray, tune


# ---------------------------------------------------------------------------------------------- processes
def marked_processes(marker: str) -> list[int]:
    """Process ids whose environment carries ``MARKER=marker`` (Linux /proc; none elsewhere)."""
    needle = f"{MARKER}={marker}".encode()
    pids = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            environ = (entry / "environ").read_bytes()
        except OSError:
            continue
        if needle in environ.split(b"\0") and int(entry.name) != os.getpid():
            pids.append(int(entry.name))
    return pids


def end_processes(pids: list[int], grace: float = 5.0) -> None:
    """SIGTERM ``pids``, then SIGKILL those still alive after ``grace`` seconds."""
    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 1.0)):
        alive = []
        for pid in pids:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, sig)
                alive.append(pid)
        deadline = time.monotonic() + wait
        while alive and time.monotonic() < deadline:
            alive = [p for p in alive if _alive(p)]
            time.sleep(0.1)
        pids = alive
        if not pids:
            return


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] != "Z"
    except OSError:
        return False


def end_left_over_session(out: Path) -> int:
    """End the processes of an earlier local Ray instance of this sweep folder (a killed driver's); returns
    how many there were."""
    path = out / SESSION_FILE
    if not path.is_file():
        return 0
    session = json.loads(path.read_text())
    if session.get("ended"):
        return 0
    marker = session.get("marker", "")
    pids = marked_processes(marker) if marker else []
    end_processes(pids)
    temp = str(session.get("temp_dir", ""))
    if temp.startswith("/tmp/cbil-ray-"):
        shutil.rmtree(temp, ignore_errors=True)
    path.unlink(missing_ok=True)
    return len(pids)


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM raises KeyboardInterrupt inside the block, as it does in every `cbil` command: ray.init puts a
    handler of its own there that ends the process at once, before the sweep could end its Ray processes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def ray_instance(out: Path, address: str | None, cpus: int | None):
    """Ray connected to ``address``, or a local instance of this sweep's own, shut down (and its processes
    ended) on leaving, also on an error or Ctrl-C."""
    ray, _ = import_ray()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    os.environ["RAY_AIR_NEW_OUTPUT"] = "0"  # no Tune status tables on the console: the sweep has its bar
    if address:
        try:
            ray.init(address=address, log_to_driver=False, logging_level="error")
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise UserError(f"--address {address}: no Ray cluster there ({str(exc).splitlines()[0]}); start one "
                            "with `ray start --head` or drop --address") from None
        try:
            with _terminate_as_interrupt():
                yield
        finally:
            ray.shutdown()
        return
    out.mkdir(parents=True, exist_ok=True)
    end_left_over_session(out)
    marker = uuid.uuid4().hex
    temp = tempfile.mkdtemp(prefix="cbil-ray-", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    write_json(out / SESSION_FILE, {"marker": marker, "driver_pid": os.getpid(), "temp_dir": temp})
    before = os.environ.get(MARKER)
    os.environ[MARKER] = marker  # every Ray process started from here inherits it
    try:
        ray.init(address="local", num_cpus=cpus or os.cpu_count(), include_dashboard=False,
                 object_store_memory=128 * 2**20, _temp_dir=temp, log_to_driver=False, logging_level="error")
        with _terminate_as_interrupt():
            yield
    finally:
        with contextlib.suppress(Exception):
            ray.shutdown()
        end_processes(marked_processes(marker))
        if before is None:
            os.environ.pop(MARKER, None)
        else:
            os.environ[MARKER] = before
        shutil.rmtree(temp, ignore_errors=True)
        write_json(out / SESSION_FILE, {"marker": marker, "driver_pid": os.getpid(), "temp_dir": temp, "ended": True})


# ---------------------------------------------------------------------------------------------- the trainable
def _watch_driver(pid: int) -> None:
    """End this worker when the driver process has gone (a killed sweep leaves no training running)."""
    def watch():
        while True:
            time.sleep(2.0)
            if not _alive(pid):
                os._exit(3)

    threading.Thread(target=watch, daemon=True, name="cbil-driver-watch").start()


def _trainable(config, trials, out, threads, evaluations, driver_pid, trial_function):
    from ray import tune

    trial = trials[config["trial"]]
    folder = Path(out) / "trials" / trial.id
    folder.mkdir(parents=True, exist_ok=True)
    if driver_pid:
        _watch_driver(driver_pid)
    with open(folder / "trial.log", "a") as log:
        log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} trial {trial.id} starts in process {os.getpid()}\n")
        log.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(log.fileno(), 1)  # the worker runs one trial: its prints go to the trial's log
        os.dup2(log.fileno(), 2)
        try:
            result = trial_function(trial, folder, threads, evaluations, report=lambda m: tune.report(m))
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
    tune.report({**{k: v for k, v in result.get("final", {}).items()}, "done": 1.0})


class _Progress:
    """Tune callback: one bar over the agent-steps of every trial (the project's progress rule)."""

    def __init__(self, bar, seen: dict, total_trials: int):
        self.bar, self.seen, self.total, self.finished = bar, seen, total_trials, 0

    def on_trial_result(self, iteration, trials, trial, result, **info):
        tid = trial.config["trial"]
        steps = result.get("agent_steps")
        if steps is not None and steps > self.seen.get(tid, 0):
            self.bar.update(steps - self.seen.get(tid, 0))
            self.seen[tid] = steps
            self.bar.set_postfix_str(f"{self.finished}/{self.total} trials done, {tid} at {int(steps):,} steps",
                                     refresh=False)

    def on_trial_complete(self, iteration, trials, trial, **info):
        self.finished += 1
        self.bar.set_postfix_str(f"{self.finished}/{self.total} trials done", refresh=False)

    on_trial_error = on_trial_complete


def run_trials(spec, trials: list, out: Path, address: str | None = None, cpus: int | None = None,
               trial_function=run_trial, bar=None, seen: dict | None = None) -> dict:
    """Run ``trials`` (the unfinished ones of ``spec``) on Ray Tune; returns trial id -> "finished", "stopped" (by
    the scheduler), "failed" (after the sweep's retries) or "interrupted". Writes stopped.json / failed.json in the
    trial folders."""
    ray, tune = import_ray()
    if not trials:
        return {}
    out = Path(out).resolve()  # Ray's workers run in Tune's folders: every path they get must be absolute
    by_id = {t.id: t for t in trials}
    with ray_instance(out, address, cpus):
        progress = _Progress(bar, seen if seen is not None else {}, len(trials)) if bar is not None else None
        callback = type("CbilProgress", (tune.Callback,), {
            k: getattr(progress, k) for k in ("on_trial_result", "on_trial_complete", "on_trial_error")})() \
            if progress is not None else None
        trainable = tune.with_parameters(_trainable, trials=by_id, out=str(out), threads=spec.threads,
                                         evaluations=spec.evaluations, driver_pid=None if address else os.getpid(),
                                         trial_function=trial_function)
        scheduler = None
        if spec.scheduler is not None:
            from ray.tune.schedulers import ASHAScheduler

            s = spec.scheduler
            scheduler = ASHAScheduler(metric=s.metric, mode=s.mode, grace_period=s.grace_updates,
                                      reduction_factor=s.reduction_factor, max_t=10**9)
        storage = out / "ray"
        shutil.rmtree(storage / "tune", ignore_errors=True)  # Tune's bookkeeping only: the trials keep theirs
        tuner = tune.Tuner(
            tune.with_resources(trainable, {"cpu": spec.cpus}),
            param_space={"trial": tune.grid_search(list(by_id))},
            tune_config=tune.TuneConfig(max_concurrent_trials=spec.max_concurrent, scheduler=scheduler,
                                        trial_name_creator=lambda t: t.config["trial"],
                                        trial_dirname_creator=lambda t: t.config["trial"], reuse_actors=False),
            run_config=tune.RunConfig(name="tune", storage_path=str(storage.resolve()), verbose=0,
                                      failure_config=tune.FailureConfig(max_failures=spec.retries),
                                      callbacks=[callback] if callback is not None else None))
        results = tuner.fit()
    status = {}
    for result in results:
        tid = result.config["trial"]
        folder = out / "trials" / tid
        if (folder / RESULT).is_file():
            status[tid] = "finished"
        elif result.error is not None:
            message = str(result.error).strip().splitlines()
            write_json(folder / FAILED, {"trial": tid, "error": message[-1] if message else repr(result.error),
                                         "retries": spec.retries})
            status[tid] = "failed"
        elif spec.scheduler is None:
            status[tid] = "interrupted"  # ended with the sweep (Ctrl-C): --resume continues it
        else:
            write_json(folder / STOPPED, {"trial": tid, "by": "asha" if spec.scheduler else "tune",
                                          "last": {k: result.metrics.get(k) for k in ("update", "agent_steps")}})
            status[tid] = "stopped"
    return status
