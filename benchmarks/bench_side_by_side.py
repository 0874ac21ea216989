"""Benchmark: what this machine gives two copies of one task run side by side, outside Dask:
the bound of a 2-worker sweep's speed-up that no sweep code can beat (issue 29).

    python benchmarks/bench_side_by_side.py [--experiment table4] [--seed 0] [--rounds 6]
                                            [--kinds pyloop,task]
                                            [--out benchmarks/results/bench_side_by_side.json]

Each copy is a new process (this script with --one): it imports the experiment, limits its
BLAS to one thread (as a sweep's worker does), says it is ready and waits for the go, so the
copies of a pair start their work together, after their imports. It then does its work
once and prints its wall and CPU time. Each round runs one copy alone and two at once,
alternated (alone first in even rounds, the pair first in odd ones: a load that drifts
favours neither).

- `task`: one run of `--experiment` for `--seed` (what a sweep's task is), in a temporary
  folder;
- `pyloop`: a pure Python integer loop (a few kilobytes of memory): on a machine whose two
  cores are really two, two copies take the time of one; if they slow down, the cores
  themselves are shared (e.g. two hyperthreads of one host core given to this virtual
  machine), not its caches or memory.

The ratio of a copy's CPU time in a pair to its CPU time alone (r) is what running beside
the other costs each: a 2-worker sweep of equal tasks cannot be more than 2 / r times faster
than 1 worker on this machine, whatever the sweep does. The machine's other processes take
the other core as a pair would: each row also gives the CPU they used meanwhile (from
/proc/stat, per second, out of 2 cores), so a run at load shows whether "alone" was alone.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import io
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYLOOP_N = 15_000_000  # about 0.7 s of a quiet core


def pyloop() -> int:
    s = 0
    for i in range(PYLOOP_N):
        s += i & 7
    return s


def one(job: dict) -> dict:
    """The child's side: get ready, wait for the go on stdin, do the work once."""
    sys.path.insert(0, str(ROOT))
    from threadpoolctl import threadpool_limits

    if job["kind"] == "task":
        from testbed.experiments import EXPERIMENTS, run_experiment

        if job["experiment"] not in EXPERIMENTS:
            raise SystemExit(f"bench_side_by_side: no experiment {job['experiment']!r}")
    threadpool_limits(limits=1)
    print("ready", flush=True)
    sys.stdin.readline()
    cpu0, t0 = time.process_time(), time.perf_counter()
    if job["kind"] == "task":
        with tempfile.TemporaryDirectory(prefix="bench_side.") as tmp:
            quiet = io.StringIO()
            with contextlib.redirect_stdout(quiet), contextlib.redirect_stderr(quiet):
                run_experiment(job["experiment"], seed=job["seed"], out=Path(tmp) / "run")
    else:
        pyloop()
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - cpu0}


def _busy_jiffies() -> int:
    fields = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:8]]
    user, nice, system, _idle, _iowait, irq, softirq = fields
    return user + nice + system + irq + softirq


def copies(job: dict, n: int) -> dict:
    """`n` copies of `job` at once: each one's wall and CPU time, and the CPU the machine's
    other processes used per second meanwhile."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, __file__, "--one", json.dumps(job)]
    procs = [subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True) for _ in range(n)]  # fmt: skip
    for p in procs:
        assert p.stdin is not None and p.stdout is not None
        if p.stdout.readline().strip() != "ready":
            raise SystemExit(f"bench_side_by_side: {job} did not start: {p.wait()}")
    busy0, t0 = _busy_jiffies(), time.perf_counter()
    for p in procs:
        assert p.stdin is not None
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = []
    for p in procs:
        stdout, _ = p.communicate(timeout=3600)
        if p.returncode != 0:
            raise SystemExit(f"bench_side_by_side: {job} failed ({p.returncode})")
        outs.append(json.loads(stdout.strip().splitlines()[-1]))
    span = time.perf_counter() - t0
    others = (_busy_jiffies() - busy0) / os.sysconf("SC_CLK_TCK") - sum(o["cpu_s"] for o in outs)
    return {"n": n, "copies": outs, "others_cpu_per_s": max(0.0, others) / span,
            "load": os.getloadavg()[0]}  # fmt: skip


def measure(job: dict, rounds: int, say=print) -> dict:
    """`rounds` of one copy alone and two at once, alternated; the medians and ratios."""
    runs: dict[int, list[dict]] = {1: [], 2: []}
    for r in range(rounds):
        for n in (1, 2) if r % 2 == 0 else (2, 1):
            doc = copies(job, n)
            runs[n].append(doc)
            cpu = ", ".join(f"{c['cpu_s']:.2f}" for c in doc["copies"])
            say(f"  side by side, {job['kind']}, {n} cop{'y' if n == 1 else 'ies'}, round "
                f"{r + 1}: CPU {cpu} s (others {doc['others_cpu_per_s']:.2f} of 2 cores, "
                f"load {doc['load']:.1f})")  # fmt: skip
    return summarise(runs)


def summarise(runs: dict[int, list[dict]]) -> dict:
    """Medians, and the ratio r as the median over the rounds of each round's own ratio (its
    pair's CPU time over its alone's, minutes apart at most: this machine's speed drifts by
    a fifth between runs a minute apart, which a ratio of medians would take for r); the
    spread of the rounds' ratios and of the alone CPU times say how much it drifted."""
    med = statistics.median
    cpu = {n: [c["cpu_s"] for d in docs for c in d["copies"]] for n, docs in runs.items()}
    wall = {n: [c["wall_s"] for d in docs for c in d["copies"]] for n, docs in runs.items()}
    by_round = [
        med(c["cpu_s"] for c in two["copies"]) / one["copies"][0]["cpu_s"]
        for one, two in zip(runs[1], runs[2])
    ]
    ratio = med(by_round)
    return {
        "alone_cpu_s": med(cpu[1]),
        "pair_cpu_s": med(cpu[2]),
        "cpu_ratio": ratio,
        "cpu_ratio_by_round": by_round,
        "alone_cpu_spread": max(cpu[1]) / min(cpu[1]),
        "alone_wall_s": med(wall[1]),
        "pair_wall_s": med(wall[2]),
        "two_over_one_throughput": 2 * med(wall[1]) / med(wall[2]),
        "bound_speedup": 2 / ratio,
        "others_cpu_per_s": {
            n: med(d["others_cpu_per_s"] for d in docs) for n, docs in runs.items()
        },
        "all_cpu_s": cpu,
    }


def table(results: dict[str, dict]) -> str:
    lines = [
        "| work | CPU alone | CPU side by side | ratio r | wall alone | wall side by side "
        "| rounds' r, min-max | alone's CPU, max over min | 2 copies' throughput over 1 "
        "| bound of 2 workers (2 / r) | others' CPU, alone / pair |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for kind, s in results.items():
        o = s["others_cpu_per_s"]
        lines.append(
            f"| {kind} | {s['alone_cpu_s']:.2f} s | {s['pair_cpu_s']:.2f} s | "
            f"**{s['cpu_ratio']:.3f}** | {s['alone_wall_s']:.2f} s | {s['pair_wall_s']:.2f} s | "
            f"{min(s['cpu_ratio_by_round']):.2f}-{max(s['cpu_ratio_by_round']):.2f} | "
            f"{s['alone_cpu_spread']:.2f} | "
            f"{s['two_over_one_throughput']:.2f}x | **{s['bound_speedup']:.2f}x** | "
            f"{o[1]:.2f} / {o[2]:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--experiment", default="table4")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--kinds", default="pyloop,task")
    ap.add_argument("--out", default="benchmarks/results/bench_side_by_side.json")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(json.loads(args.one))))
        return
    started = dt.datetime.now().isoformat(timespec="seconds")
    load_before = os.getloadavg()
    results = {}
    for kind in args.kinds.split(","):
        job = {"kind": kind, "experiment": args.experiment, "seed": args.seed}
        results[kind] = measure(job, args.rounds)
    print(f"\n## bench_side_by_side, {started}, load average before {load_before[0]:.2f}, "
          f"after {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores; task: "
          f"{args.experiment} seed {args.seed}; medians of {args.rounds} rounds)\n")  # fmt: skip
    print(table(results))
    doc = {"benchmark": "bench_side_by_side", "date": started,
           "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                       "load_average_before": load_before,
                       "load_average_after": os.getloadavg()},
           "experiment": args.experiment, "seed": args.seed, "rounds": args.rounds,
           "results": results}  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
