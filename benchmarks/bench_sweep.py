"""`cbil sweep` as a user meets it: resume after a kill, a Ray cluster by --address, and Ray's overhead.

    python benchmarks/bench_sweep.py [--check resume cluster overhead] [--out runs/bench_sweep]

resume    the tiny sweep (examples/sweeps/tiny.toml, one trial at a time, 3x the steps so that a trial lasts)
          run through, then again killed (SIGTERM, as Ctrl-C) during its second trial and continued with
          --resume: the finished trials' figures must equal the uninterrupted run's, the resumed one's are
          printed beside them (its environments restart from the checkpoint's policy with fresh layouts);
          and a third run killed with SIGKILL, whose left Ray processes the --resume ends.
cluster   a Ray head started on this machine (`ray start --head`, its processes marked and ended by process
          id, never `ray stop`), the tiny sweep run with --address against it: the same table as a local run.
overhead  a 4-trial sweep on 2 cores (2 at a time) against the same 4 trainings and compare runs as plain
          `cbil train` + `cbil compare` processes, two at a time in the background: Ray's cost on one machine.

Each check prints its figures and a PASS/FAIL line; the JSON of all of them goes to --out/bench_sweep.json.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "examples" / "sweeps" / "tiny.toml"
FIGURES = ("compare.mean", "compare.latent_0_js", "reward", "style_reward", "disc_acc_policy")


def sweep_file(folder: Path, **changes) -> Path:
    """tiny.toml with its relative paths made absolute and ``changes`` (field = TOML value) applied."""
    text = TINY.read_text()
    for name in ("tiny_tank.toml", "milling_tracks.txt"):
        text = text.replace(f'"{name}"', f'"{ROOT / "examples" / "sweeps" / name}"')
    for key, value in changes.items():
        lines = text.splitlines()
        lines = [f"{key} = {value}" if line.split("=")[0].strip() == key else line for line in lines]
        text = "\n".join(lines) + "\n"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"tiny_{uuid.uuid4().hex[:6]}.toml"
    path.write_text(text)
    return path


def cbil(*args, env=None, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "cbil_taichi.cli", *map(str, args)], env=env, **kwargs)


def run_sweep(path: Path, out: Path, *extra) -> float:
    t0 = time.perf_counter()
    proc = cbil("sweep", path, "--out", out, "--quiet", *extra, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True)
    text, _ = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"cbil sweep {path} failed:\n{text}")
    return time.perf_counter() - t0


def table(out: Path) -> dict:
    with open(out / "results.csv", newline="") as fh:
        return {r["trial"]: r for r in csv.DictReader(fh)}


def session_marker(out: Path) -> str:
    """The marker of the last local Ray instance the sweep in ``out`` started."""
    from cbil_taichi.sweep.ray_runner import SESSION_FILE

    return json.loads((out / SESSION_FILE).read_text())["marker"]


def ray_left(marker: str) -> int:
    """Processes still running of the Ray instance with ``marker``."""
    from cbil_taichi.sweep.ray_runner import marked_processes

    return len(marked_processes(marker))


def kill_during_second_trial(path: Path, out: Path, sig: int) -> None:
    proc = cbil("sweep", path, "--out", out, "--quiet", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    second = out / "trials" / "t001"
    while not ((out / "trials" / "t000" / "result.json").is_file() and (second / "checkpoint.npz").is_file()):
        if proc.poll() is not None:
            raise SystemExit("the sweep ended before its second trial checkpointed; raise the steps")
        time.sleep(0.5)
    proc.send_signal(sig)
    proc.wait(timeout=120)


def check_resume(work: Path) -> dict:
    path = sweep_file(work, max_concurrent=1, steps=12288)
    whole, cut, killed = work / "resume_whole", work / "resume_cut", work / "resume_killed"
    for d in (whole, cut, killed):
        shutil.rmtree(d, ignore_errors=True)
    t_whole = run_sweep(path, whole)
    kill_during_second_trial(path, cut, signal.SIGTERM)
    left_after_term = ray_left(session_marker(cut))
    t_resume = run_sweep(path, cut, "--resume")
    kill_during_second_trial(path, killed, signal.SIGKILL)
    time.sleep(3)
    killed_marker = session_marker(killed)
    left_after_kill = ray_left(killed_marker)
    run_sweep(path, killed, "--resume")
    left_after_resume = ray_left(killed_marker)
    a, b = table(whole), table(cut)
    starts = {t: (cut / "trials" / t / "trial.log").read_text().count(" starts in process") for t in a}
    rows = []
    for trial in sorted(a):
        rows.append({"trial": trial, "starts": starts[trial],
                     **{f: (a[trial].get(f), b[trial].get(f)) for f in FIGURES}})
    finished_equal = all(a[t][f] == b[t][f] for t in ("t000",) for f in FIGURES)
    untouched_equal = all(a[t][f] == b[t][f] for t in ("t002", "t003") for f in FIGURES)
    print("trial  starts  " + "  ".join(f"{f} (whole / resumed sweep)" for f in FIGURES[:2]))
    for r in rows:
        print(f"{r['trial']}   {r['starts']}       " + "   ".join(f"{r[f][0]} / {r[f][1]}" for f in FIGURES[:2]))
    ok = finished_equal and untouched_equal and starts["t000"] == 1 and starts["t001"] == 2 \
        and left_after_term == 0 and left_after_resume == 0
    print(f"{'PASS' if ok else 'FAIL'} resume: t000 (finished before the kill) equal: {finished_equal}; t002-t003 "
          f"(started after the resume) equal: {untouched_equal}; Ray processes left after SIGTERM "
          f"{left_after_term}, after SIGKILL {left_after_kill} (ended by the --resume: {left_after_resume} left); "
          f"uninterrupted {t_whole:.0f} s, the resume's part {t_resume:.0f} s")
    return {"rows": rows, "finished_equal": finished_equal, "later_trials_equal": untouched_equal,
            "ray_left_after_sigterm": left_after_term, "ray_left_after_sigkill": left_after_kill,
            "ray_left_after_resume": left_after_resume, "seconds_whole": t_whole, "seconds_resume": t_resume,
            "pass": ok}


def check_cluster(work: Path) -> dict:
    path = sweep_file(work)
    local, remote = work / "cluster_local", work / "cluster_remote"
    for d in (local, remote):
        shutil.rmtree(d, ignore_errors=True)
    t_local = run_sweep(path, local)
    marker = uuid.uuid4().hex
    env = {**os.environ, "CBIL_BENCH_CLUSTER": marker, "RAY_USAGE_STATS_ENABLED": "0"}
    temp = Path(f"/tmp/cbil-ray-bench-{marker[:6]}")
    port = 26379
    ray = Path(sys.executable).with_name("ray")
    subprocess.run([str(ray), "start", "--head", f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
                    f"--temp-dir={temp}", "--disable-usage-stats"], env=env, check=True, capture_output=True)
    try:
        t_remote = run_sweep(path, remote, "--address", f"127.0.0.1:{port}")
    finally:
        from cbil_taichi.sweep.ray_runner import end_processes

        pids = []
        for entry in Path("/proc").glob("[0-9]*"):
            try:
                if f"CBIL_BENCH_CLUSTER={marker}".encode() in (entry / "environ").read_bytes():
                    pids.append(int(entry.name))
            except OSError:
                pass
        end_processes(pids)
        shutil.rmtree(temp, ignore_errors=True)
    a, b = table(local), table(remote)
    equal = all(a[t][f] == b[t][f] for t in a for f in FIGURES)
    for t in sorted(a):
        print(f"{t}  local {a[t]['compare.mean']}  cluster {b[t]['compare.mean']}")
    print(f"{'PASS' if equal else 'FAIL'} cluster: the same table by --address as locally: {equal} "
          f"(local {t_local:.0f} s, cluster {t_remote:.0f} s)")
    return {"equal": equal, "seconds_local": t_local, "seconds_cluster": t_remote, "pass": equal}


def check_overhead(work: Path) -> dict:
    path = sweep_file(work, steps=12288)
    out = work / "overhead_sweep"
    shutil.rmtree(out, ignore_errors=True)
    t_sweep = run_sweep(path, out)
    from cbil_taichi.sweep.spec import load_sweep, option_argv, train_parser

    spec = load_sweep(path)
    plain = work / "overhead_plain"
    shutil.rmtree(plain, ignore_errors=True)
    parser = train_parser()
    env = {**os.environ, "CBIL_THREADS": "1", "OMP_NUM_THREADS": "1"}
    evaluation = spec.evaluations[0]
    from cbil_taichi.sweep.spec import command_parser

    eval_argv = option_argv(command_parser("compare"), evaluation.options)

    def job(trial):
        folder = plain / trial.id
        train = [sys.executable, "-m", "cbil_taichi.cli", "train", *option_argv(parser, trial.options),
                 "--out", str(folder), "--threads", "1", "--quiet"]
        compare = [sys.executable, "-m", "cbil_taichi.cli", "compare", *eval_argv, "--prior",
                   str(folder / "prior.npz"), "--controllers", "", "--quiet", "--json", str(folder / "compare.json")]
        return subprocess.Popen(["bash", "-c", " ".join(map(_quote, train)) + " > /dev/null && "
                                 + " ".join(map(_quote, compare)) + " > /dev/null"], env=env)

    t0 = time.perf_counter()
    queue, running = list(spec.expand()), []
    while queue or running:
        while queue and len(running) < 2:
            running.append(job(queue.pop(0)))
        time.sleep(0.5)
        for p in [p for p in running if p.poll() is not None]:
            if p.returncode != 0:
                raise SystemExit("a plain cbil train / compare job failed")
            running.remove(p)
    t_plain = time.perf_counter() - t0
    print(f"4 trials on 2 cores: cbil sweep {t_sweep:.0f} s, plain cbil train + compare two at a time "
          f"{t_plain:.0f} s: the sweep takes {t_sweep / t_plain:.2f}x")
    return {"seconds_sweep": t_sweep, "seconds_plain": t_plain, "ratio": t_sweep / t_plain}


def _quote(text: str) -> str:
    import shlex

    return shlex.quote(str(text))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", nargs="+", default=["resume", "cluster", "overhead"],
                        choices=("resume", "cluster", "overhead"))
    parser.add_argument("--out", default="runs/bench_sweep")
    args = parser.parse_args()
    work = Path(args.out).resolve()
    work.mkdir(parents=True, exist_ok=True)
    results = {}
    for check in args.check:
        print(f"--- {check}", flush=True)
        results[check] = {"resume": check_resume, "cluster": check_cluster, "overhead": check_overhead}[check](work)
    (work / "bench_sweep.json").write_text(json.dumps(results, indent=1))
    print(f"wrote {work / 'bench_sweep.json'}")
    return 0 if all(r.get("pass", True) for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
