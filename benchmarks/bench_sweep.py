"""Benchmark: the fixed cost of `h4 sweep` and the speed-up of 2 workers over 1, with the
workers forked (the default on Linux) beside spawned (Dask's default, main's before issue 29),
all in the same run and interleaved.

    python benchmarks/bench_sweep.py [--experiment table4] [--seeds 0-7] [--rounds 1]
                                     [--fixed-rounds 3] [--methods fork,spawn]
                                     [--side-rounds 3]
                                     [--out benchmarks/results/bench_sweep.json]

Each sweep runs in a new process (as `h4 sweep` does: the first sweep of a process also imports
Dask's scheduler, and with `--dashboard` bokeh's server), calling testbed.sweep.execute with a
timeline, and reports its stages (time.time() stamps from the sweep and from the task's worker:
cluster up, first task started and imported, last result, cluster closed, outputs written), its CPU
time (the sweep's process and, once reaped, its workers) and the tasks' own CPU time.

- **Fixed cost**: a sweep of one task that does nothing (the probe experiment of
  tests/sweep_experiments.py): execute's wall time minus the task's own; `--fixed-rounds`
  times each start method, interleaved.
- **Speed-up**: `--seeds` of `--experiment` on 1 worker and on 2, each start method,
  interleaved per round; the ratio of the wall times (medians over the rounds). The same
  sweep.json apart from times is checked. On a busy machine the ratio says more about the
  load than about the sweep, so the table also gives what a quiet machine would take from
  the measured parts: the fixed cost plus the tasks' CPU time on one worker against the fixed
  cost plus the busier worker's CPU time on two (the tasks' CPU time is what they need of a
  core however busy the machine is). It also gives, seed by seed, how much more CPU time a
  task took on 2 workers than on 1 (the median ratio), and how long the first worker to
  finish sat idle while the other still ran a task (the end's imbalance).
- **The machine's bound** (`--side-rounds`, 0 to skip): the first seed's task outside Dask,
  alone against two copies at once, and a pure Python loop the same way
  (benchmarks/bench_side_by_side.py): the ratio r of a copy's CPU time beside the other to
  its CPU time alone is what the machine charges each of two workers, whatever the sweep's
  code does. If the sweep's own ratio (above) is about r, the machine accounts for it; if it
  is larger, the sweep does.

Prints markdown tables and writes the numbers as JSON (machine, date and load included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import io
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

T_BOOT = time.time()  # before the imports: a sweep command's start-up is reported too
ROOT = Path(__file__).resolve().parents[1]
TARGET_FIXED_S = 1.5  # issue 29
TARGET_SPEEDUP = 1.6  # issue 29, 2 workers on 8 table4 tasks on a quiet machine


def one_sweep(job: dict) -> dict:
    """One sweep in this process (the child's side of `--one`): its timeline, CPU and tasks."""
    sys.path.insert(0, str(ROOT))
    import tests.sweep_experiments  # noqa: F401  (registers the probe experiment)
    from testbed.sweep import execute
    from testbed.sweep_spec import SweepSpec, parse_seeds

    imported = time.time()
    with tempfile.TemporaryDirectory(prefix="bench_sweep.") as tmp:
        spec = SweepSpec(job["experiment"], parse_seeds(job["seeds"]), {}, job["options"],
                         Path(tmp) / "sweep")  # fmt: skip
        timeline: dict = {}
        cpu0 = time.process_time()
        records = execute(spec, workers=job["workers"], stream=io.StringIO(), timeline=timeline,
                          start_method=job["method"], dashboard=job["dashboard"])  # fmt: skip
        cpu_self = time.process_time() - cpu0
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    failed = [r for r in records if r["error"]]
    return {
        "job": job,
        "boot": T_BOOT,
        "imported": imported,
        "timeline": timeline,
        "cpu_sweep_process_s": cpu_self,
        "cpu_workers_s": children.ru_utime + children.ru_stime,
        "tasks": records,
        "failed": failed[0]["error"] if failed else None,
        "load_after": os.getloadavg()[0],
    }


def run_job(job: dict) -> dict:
    """`job` in a new process (this script with --one), its answer parsed."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run([sys.executable, __file__, "--one", json.dumps(job)], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=3600)  # fmt: skip
    if res.returncode != 0:
        raise SystemExit(f"bench_sweep: {job} failed:\n{res.stderr[-3000:]}")
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    if doc["failed"]:
        raise SystemExit(f"bench_sweep: {job}: a task failed: {doc['failed']}")
    return doc


def stages(doc: dict) -> dict[str, float]:
    """The sweep's stages in seconds: imports (the process's start-up), cluster start, first
    task's start and import on its worker, the tasks, closing, writing; `wall` is execute's."""
    t = doc["timeline"]
    return {
        "startup_imports": doc["imported"] - doc["boot"],
        "cluster_start": t["cluster_up"] - t["start"],
        "to_first_task": t["first_task_started"] - t["cluster_up"],
        "first_task_import": t["first_task_imported"] - t["first_task_started"],
        "tasks_to_last_result": t["last_result"] - t["first_task_imported"],
        "cluster_close": t["cluster_closed"] - t["last_result"],
        "outputs": t["written"] - t["cluster_closed"],
        "wall": t["written"] - t["start"],
    }


def task_seconds(doc: dict) -> tuple[float, float, float]:
    """The tasks' own wall time summed, their CPU time summed, and the CPU time of the worker
    that had the most (what a quiet machine's wall time is bounded by)."""
    wall = sum(t["elapsed_s"] for t in doc["tasks"])
    per_worker: dict[int, float] = {}
    for w in doc["timeline"]["workers"]:
        per_worker[w["pid"]] = per_worker.get(w["pid"], 0.0) + w["cpu_s"]
    return wall, sum(per_worker.values()), max(per_worker.values())


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--experiment", default="table4")
    ap.add_argument("--seeds", default="0-7")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--fixed-rounds", type=int, default=3)
    ap.add_argument("--methods", default="fork,spawn")
    ap.add_argument("--side-rounds", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/bench_sweep.json")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # a child: one sweep, JSON on stdout
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one_sweep(json.loads(args.one))))
        return
    methods = args.methods.split(",")
    load_before = os.getloadavg()
    started = dt.datetime.now().isoformat(timespec="seconds")
    variants = [(m, False) for m in methods] + [("fork", True)] * ("fork" in methods)
    fixed: dict[str, list[dict]] = {variant_name(*v): [] for v in variants}
    for r in range(args.fixed_rounds):
        for m, dashboard in variants:
            job = {"experiment": "sweep-probe", "seeds": "0", "options": {}, "workers": 1,
                   "method": m, "dashboard": dashboard}  # fmt: skip
            doc = run_job(job)
            fixed[variant_name(m, dashboard)].append(doc)
            print(f"  fixed cost, {variant_name(m, dashboard)}, round {r + 1}: "
                  f"{fixed_s(doc):.2f} s (load {os.getloadavg()[0]:.1f})", flush=True)  # fmt: skip
    speed: dict[str, dict[int, list[dict]]] = {m: {1: [], 2: []} for m in methods}
    speed = speed if args.rounds else {}
    for r in range(args.rounds):
        for m in methods:
            for w in (1, 2) if r % 2 == 0 else (2, 1):  # a load that drifts favours neither
                job = {"experiment": args.experiment, "seeds": args.seeds, "options": {},
                       "workers": w, "method": m, "dashboard": False}  # fmt: skip
                doc = run_job(job)
                speed[m][w].append(doc)
                print(f"  {args.experiment} --seeds {args.seeds}, {m}, {w} worker(s), round "
                      f"{r + 1}: {stages(doc)['wall']:.1f} s (load {os.getloadavg()[0]:.1f})",
                      flush=True)  # fmt: skip
    side = side_by_side(args)
    report(args, methods, fixed, speed, side, load_before, started)


def side_by_side(args) -> dict:
    """bench_side_by_side's measurement of the first seed's task and of the pure loop."""
    if not args.side_rounds:
        return {}
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_side_by_side as side

    from testbed.sweep_spec import parse_seeds

    seed = parse_seeds(args.seeds)[0]
    return {
        kind: side.measure(
            {"kind": kind, "experiment": args.experiment, "seed": seed},
            args.side_rounds,
            say=lambda m: print(m, flush=True),
        )
        for kind in ("pyloop", "task")
    }


def variant_name(method: str, dashboard: bool) -> str:
    return method + (", --dashboard" if dashboard else "")


def fixed_s(doc: dict) -> float:
    """A one-task sweep's wall time less the task's own (run_task's)."""
    return stages(doc)["wall"] - sum(t["elapsed_s"] for t in doc["tasks"])


def without_times(doc: dict) -> list[dict]:
    return [{k: v for k, v in t.items() if k != "elapsed_s"} for t in doc["tasks"]]


def report(args, methods, fixed, speed, side, load_before, started) -> None:
    result: dict = {
        "benchmark": "bench_sweep",
        "date": started,
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
        },
        "experiment": args.experiment,
        "seeds": args.seeds,
        "rounds": args.rounds,
        "targets": {"fixed_s": TARGET_FIXED_S, "speedup": TARGET_SPEEDUP},
    }
    print(f"\n## bench_sweep, {started}, load average before {load_before[0]:.2f}, "
          f"after {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)\n")  # fmt: skip
    result["fixed"] = report_fixed(args, fixed)
    result["speedup"] = report_speed(args, speed, result["fixed"])
    result["side_by_side"] = report_side(side, result["speedup"])
    for row in result["speedup"].values():
        row.pop("_parts", None)
    result["identical_sweep_json"] = all(
        without_times(by_w[1][0]) == without_times(by_w[2][0]) for by_w in speed.values()
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nsame sweep.json apart from times (1 and 2 workers): "
          f"{result['identical_sweep_json']}; wrote {out}")  # fmt: skip
    if not result["identical_sweep_json"]:
        raise SystemExit("the sweeps on 1 and 2 workers differ")


def report_fixed(args, fixed: dict[str, list[dict]]) -> dict:
    med = statistics.median
    print("Fixed cost: a sweep of one task that does nothing, each in a new process (medians "
          f"of {args.fixed_rounds}), seconds; CPU: the sweep's process and its workers"
          "\n")  # fmt: skip
    names = list(stages(next(iter(fixed.values()))[0]))
    print("| start method | fixed cost | " + " | ".join(names) + " | CPU |")
    print("|---|---:|" + "---:|" * len(names) + "---:|")
    out = {}
    for variant, docs in fixed.items():
        st = {n: med(stages(d)[n] for d in docs) for n in names}
        cpu = med(d["cpu_sweep_process_s"] + d["cpu_workers_s"] for d in docs)
        fc = med(fixed_s(d) for d in docs)
        out[variant] = {"fixed_s": fc, "stages_s": st, "cpu_s": cpu,
                        "all_fixed_s": [fixed_s(d) for d in docs]}  # fmt: skip
        cells = " | ".join(f"{st[n]:.2f}" for n in names)
        print(f"| {variant} | **{fc:.2f}** | {cells} | {cpu:.2f} |")
    if "fork" in out and "spawn" in out:
        print(f"\nfork: {out['fork']['fixed_s']:.2f} s (target < {TARGET_FIXED_S} s on a quiet "
              f"machine; its CPU {out['fork']['cpu_s']:.2f} s is about a quiet machine's wall "
              f"time, its stages running one after the other), spawn (main before issue 29): "
              f"{out['spawn']['fixed_s'] / out['fork']['fixed_s']:.1f}x fork's\n")  # fmt: skip
    return out


def cpu_ratio_by_seed(one: dict, two: dict, key: str = "thread_cpu_s") -> float:
    """The median over the seeds of a task's CPU time on 2 workers over its time on 1: of the
    task's own thread (the worker's event loop left out: its ticks and heartbeats cost CPU
    per second of wall, and on a busy machine a 2-worker task's wall is longer) or, with
    key "cpu_s", of the worker's whole process."""
    cpu1 = {w["seed"]: w[key] for w in one["timeline"]["workers"]}
    return statistics.median(w[key] / cpu1[w["seed"]] for w in two["timeline"]["workers"])


def loop_cpu_per_task(doc: dict) -> float:
    """The median CPU time a worker spent outside the task's thread during a task (its
    event loop: Dask's ticks, heartbeats, the profiler if on)."""
    return statistics.median(w["cpu_s"] - w["thread_cpu_s"] for w in doc["timeline"]["workers"])


def idle_tail(doc: dict) -> float:
    """How long the first worker to run out of tasks waited for the last one to finish."""
    ends: dict[int, float] = {}
    for w in doc["timeline"]["workers"]:
        ends[w["pid"]] = max(ends.get(w["pid"], 0.0), w["ended"])
    return max(ends.values()) - min(ends.values()) if len(ends) > 1 else 0.0


def quiet_speedup(fixed_cpu: float, one: dict, two: dict, slowdown: float = 1.0) -> float:
    """What a quiet machine would give, from the measured parts: the fixed cost (its CPU
    time: its stages run one after the other) plus every task's CPU time on one worker,
    against the fixed cost plus the busier worker's tasks on two (each worker on a core of
    its own). The tasks' CPU times are the 1-worker sweep's, by seed (on a busy machine two
    workers of one sweep take each other's cache and inflate theirs), and the second worker
    pays the first task's warm-up again (its lazy imports and caches: the first task's CPU
    time less the median of the others'). `slowdown`: what running beside the other worker
    costs each task on this machine (bench_side_by_side's r; 1 leaves it out)."""
    ran = one["timeline"]["workers"]
    cpu = {w["seed"]: w["cpu_s"] for w in ran}
    first = min(ran, key=lambda w: w["started"])
    rest = [w["cpu_s"] for w in ran if w is not first]
    warm_up = max(0.0, first["cpu_s"] - statistics.median(rest)) if rest else 0.0
    per_worker: dict[int, float] = {}
    for w in two["timeline"]["workers"]:
        per_worker[w["pid"]] = per_worker.get(w["pid"], 0.0) + cpu[w["seed"]]
    busier = max(per_worker.values()) * slowdown
    return (fixed_cpu + sum(cpu.values())) / (fixed_cpu + busier + warm_up)


def report_speed(args, speed: dict[str, dict[int, list[dict]]], fixed: dict) -> dict:
    med = statistics.median
    if not speed:
        return {}
    print(f"Speed-up: {args.experiment} --seeds {args.seeds}, 1 worker against 2 (medians of "
          f"{args.rounds}), seconds; fixed part: the sweep's wall time outside its tasks"
          "\n")  # fmt: skip
    print("| start method | workers | wall | fixed part | tasks' wall | tasks' CPU "
          "| busiest worker's CPU | load after |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    out = {}
    for m, by_w in speed.items():
        row: dict = {}
        for w, docs in by_w.items():
            tl = [d["timeline"] for d in docs]
            wall = med(stages(d)["wall"] for d in docs)
            part = med(stages(d)["wall"] - (t["last_result"] - t["first_task_imported"])
                       for d, t in zip(docs, tl))  # fmt: skip
            tw, tc, busiest = (med(x) for x in zip(*(task_seconds(d) for d in docs)))
            row[w] = {"wall_s": wall, "fixed_part_s": part, "task_wall_s": tw, "task_cpu_s": tc,
                      "busiest_worker_cpu_s": busiest,
                      "all_wall_s": [stages(d)["wall"] for d in docs]}  # fmt: skip
            print(f"| {m} | {w} | {wall:.1f} | {part:.1f} | {tw:.1f} | {tc:.1f} | {busiest:.1f} "
                  f"| {docs[-1]['load_after']:.1f} |")  # fmt: skip
        measured = row[1]["wall_s"] / row[2]["wall_s"]
        fc = fixed.get(m, {}).get("cpu_s", row[1]["fixed_part_s"])
        quiet = quiet_speedup(fc, by_w[1][0], by_w[2][0])
        row["measured_speedup"], row["quiet_speedup_from_parts"] = measured, quiet
        row["best_of_rounds_speedup"] = min(row[1]["all_wall_s"]) / min(row[2]["all_wall_s"])
        pairs = list(zip(*by_w.values()))
        row["task_cpu_ratio_2_over_1"] = med(cpu_ratio_by_seed(a, b) for a, b in pairs)
        row["process_cpu_ratio_2_over_1"] = med(cpu_ratio_by_seed(a, b, "cpu_s") for a, b in pairs)
        row["loop_cpu_per_task_s"] = {w: med(loop_cpu_per_task(d) for d in docs)
                                      for w, docs in by_w.items()}  # fmt: skip
        row["idle_tail_s"] = med(idle_tail(d) for d in by_w[2])
        row["_parts"] = (fc, by_w[1][0], by_w[2][0])  # for report_side's bound (not written)
        out[m] = row
        print(
            f"| {m} | **speed-up** | **{measured:.2f}x** measured | "
            f"{row['best_of_rounds_speedup']:.2f}x best of rounds | "
            f"**{quiet:.2f}x** quiet, from the parts | | (target {TARGET_SPEEDUP}x) | |"
        )
    for m, row in out.items():
        loop = row["loop_cpu_per_task_s"]
        print(f"\n{m}: a task's CPU time on 2 workers over 1, median over the seeds: "
              f"{row['task_cpu_ratio_2_over_1']:.3f} its thread's, "
              f"{row['process_cpu_ratio_2_over_1']:.3f} its worker's (the worker's event loop "
              f"took {loop[1]:.2f} s a task on 1 worker, {loop[2]:.2f} s on 2); the end's "
              f"imbalance (a worker idle while the other finished): "
              f"{row['idle_tail_s']:.2f} s")  # fmt: skip
    return out


def report_side(side: dict, speed: dict) -> dict:
    """bench_side_by_side's table, and the sweep's own CPU ratios beside the machine's."""
    if not side:
        return {}
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_side_by_side

    print("\nThe machine's bound: the first seed's task and a pure Python loop outside Dask, "
          "one copy alone against two at once (benchmarks/bench_side_by_side.py)\n")  # fmt: skip
    print(bench_side_by_side.table(side))
    r, by_round = side["task"]["cpu_ratio"], side["task"]["cpu_ratio_by_round"]
    for m, row in speed.items():
        fc, one, two = row["_parts"]
        row["quiet_speedup_with_machine_r"] = quiet_speedup(fc, one, two, slowdown=r)
        print(f"\n{m}: a quiet machine's speed-up from the parts, each task on 2 workers r = "
              f"{r:.3f} times its CPU alone: **{row['quiet_speedup_with_machine_r']:.2f}x** "
              f"(target {TARGET_SPEEDUP}x)")  # fmt: skip
        print(f"\n{m}: the sweep's tasks' threads took {row['task_cpu_ratio_2_over_1']:.3f}x "
              f"their CPU on 2 workers, the same task side by side outside Dask {r:.3f}x: "
              f"(its rounds {min(by_round):.3f} to {max(by_round):.3f}): "
              f"{'within' if row['task_cpu_ratio_2_over_1'] <= max(by_round) else 'above'}"
              " the machine's own spread")  # fmt: skip
    return side


if __name__ == "__main__":
    main()
