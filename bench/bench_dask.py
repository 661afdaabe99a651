"""Benchmark: `khc compile --executor dask` on a local Dask cluster against the local process
pool (issue 19, docs/hierarchy.md "Dask").

    python bench/bench_dask.py [--config 3x3x3] [--workers 2] [--repeat 1] [--tasks 400]

Starts a scheduler and ``--workers`` single-threaded worker processes on 127.0.0.1, then

1. the per-task scheduling cost: ``--tasks`` trivial tasks submitted at once (the cost per task
   when the cluster is kept busy), and 50 submitted one after the other, each waited for (the
   round trip of one batch);
2. cold compiles (``--no-cache``) of ``khc gen --config CONFIG`` with ``--jobs 1``, ``--jobs 2``
   and ``--executor dask``, each in a fresh ``khc`` process (``time_s`` is the command's own
   figure, from its start to the artefact written; ``wall`` adds Python's start and imports),
   checking that the three artefacts are the same bytes;
3. one compile through the cluster in this process, for the workers' compute time per task and
   the batches it took, from which the scheduling share and the model for N workers follow.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _noop(x: int) -> int:
    return x


def _import_khc() -> None:
    import khc.hierarchy.cluster  # noqa: F401  (what a batch's unpickling imports)
    import khc.solvers  # noqa: F401


def _khc(args: list[str], env: dict) -> tuple[dict, float]:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "khc", *args], check=True, env=env,
                         capture_output=True, text=True, timeout=3600)
    return json.loads(out.stdout), time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="3x3x3")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--tasks", type=int, default=400)
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    print(f"load average at the start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    with local_cluster(args.workers) as (cluster, client):
        # a fresh worker imports khc (numpy, scipy) with its first task: ~1-2 s here, paid once
        # per worker; the timed compiles below find the workers warm
        print(f"workers' first import of khc: {warm_workers(client):.2f} s")
        per_task, trip = scheduling_costs(client, args.tasks)
        print(f"scheduling: {per_task * 1e3:.2f} ms per task kept in flight ({args.tasks} "
              f"trivial tasks at once); {trip * 1e3:.2f} ms round trip of one task (median of "
              "50, each waited for)")
        with tempfile.TemporaryDirectory() as tmp:
            world = Path(tmp) / "w.kh"
            subprocess.run([sys.executable, "-m", "khc", "gen", "--config", args.config, "-o",
                            str(world)], check=True)
            runs = {"local --jobs 1": ["--jobs", "1"], "local --jobs 2": ["--jobs", "2"],
                    f"dask, {args.workers} workers": ["--executor", "dask", "--scheduler",
                                                      cluster.scheduler_address]}
            arts = {}
            for name, extra in runs.items():
                times = []
                for r in range(args.repeat):
                    out = Path(tmp) / f"{len(arts)}-{r}.hpomdp"
                    summary, wall = _khc(["compile", str(world), "-o", str(out), "--no-cache",
                                          "--format", "json", *extra], dict(os.environ))
                    times.append((summary["time_s"], wall, summary["stages"]["build"],
                                  summary["batches"]))
                    arts.setdefault(name, out.read_bytes())
                t, wall, build, batches = min(times)
                print(f"{args.config} {name}: time_s {t:.2f} (wall {wall:.2f}), build "
                      f"{build:.2f} s, {summary['solved']} solved in {batches} submissions")
            same = len(set(arts.values())) == 1
            print(f"artefacts the same bytes: {same}")
            print_model(measure_model(cluster.scheduler_address, world, per_task))
    return 0 if same else 1


@contextmanager
def local_cluster(workers: int):
    """A scheduler and ``workers`` single-threaded worker processes on 127.0.0.1, and a client
    of it: yields ``(cluster, client)``. BLAS at one thread, as the local pool and ``dask
    worker``'s nanny have it, and khc importable in the workers (``PYTHONPATH``)."""
    import distributed

    os.environ["PYTHONPATH"] = str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")
    for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(k, "1")
    with distributed.LocalCluster(n_workers=workers, processes=True, threads_per_worker=1,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
        yield cluster, client


def warm_workers(client) -> float:
    """Seconds the workers' first import of khc takes (numpy, scipy: paid once per worker),
    so that the timed compiles find them warm."""
    client.gather(client.map(_noop, range(20), pure=False))
    t0 = time.perf_counter()
    client.run(_import_khc)
    return time.perf_counter() - t0


def scheduling_costs(client, tasks: int) -> tuple[float, float]:
    """(seconds per task kept in flight: ``tasks`` trivial tasks submitted at once; the median
    round trip of one task submitted and waited for, of 50)."""
    t0 = time.perf_counter()
    client.gather(client.map(_noop, range(tasks), pure=False))
    per_task = (time.perf_counter() - t0) / tasks
    trips = []
    for i in range(50):
        t0 = time.perf_counter()
        client.submit(_noop, i, pure=False).result()
        trips.append(time.perf_counter() - t0)
    return per_task, statistics.median(trips)


#: the worker counts the model is printed for
MODEL_N = (1, 2, 4, 8, 16, 64)


def measure_model(address: str, world: Path, per_task: float) -> dict:
    """The costs the model for N workers is made of, measured in this process: one compile
    through the cluster (its stages, the workers' compute time per task, the batches) and one
    with every solve done in this process (the build's own work = its build stage less its
    solving time). Seconds, as a dict (``print_model`` says what each is)."""
    from khc.hierarchy.cluster import Cluster
    from khc.hierarchy.compile import compile_world, options_from

    made = []
    with Cluster(address) as c:
        def solvers(stack: ExitStack, jobs: int):
            made.append(c.solvers(stack, jobs))
            return made[-1]

        t0 = time.perf_counter()
        compiled = compile_world(world, options_from(), cache_dir=False, solvers=solvers)
        total = time.perf_counter() - t0
    s = made[0]
    build = compiled.timings.stages["build"]
    # the first hierarchy (a 10k world's is ~4 GB) need not stay alive through the second
    del compiled
    gc.collect()
    # the build's own work (local POMDPs, numbering, keys, levels), apart from the solves:
    # one process that solves everything itself, its solving time taken off
    from khc.hierarchy.build import _Solving

    alone = []

    def inline(stack: ExitStack, jobs: int):
        alone.append(_Solving(stack, 1))
        return alone[-1]

    one = compile_world(world, options_from(), cache_dir=False, solvers=inline)
    return {"total_s": total, "build_s": build, "rest_s": total - build, "tasks": s.answered,
            "solves_s": s.spent, "batches": s.batches, "per_task_s": per_task,
            "sched_s": s.batches * per_task, "one_build_s": one.timings.stages["build"],
            "one_solving_s": alone[0].spent,
            "own_s": one.timings.stages["build"] - alone[0].spent}


def model_bounds(m: dict, n: int) -> tuple[float, float]:
    """T(N) for ``n`` worker threads: (lower, upper). Upper: the stages before the build + the
    build's own work + the solves / N + the scheduler, one after the other; lower: the process
    builds while the workers solve, so max(own work, solves / N) instead of their sum."""
    lo = m["rest_s"] + max(m["own_s"], m["solves_s"] / n) + m["sched_s"]
    return lo, m["rest_s"] + m["own_s"] + m["solves_s"] / n + m["sched_s"]


def print_model(m: dict) -> None:
    work = m["solves_s"]
    print(f"in-process compile through the cluster: {m['total_s']:.2f} s ({m['build_s']:.2f} s "
          f"build), {m['tasks']} tasks of {work / max(m['tasks'], 1) * 1e3:.1f} ms mean compute "
          f"({work:.2f} s in all) in {m['batches']} batches: "
          f"{work / max(m['batches'], 1) * 1e3:.0f} ms of work per batch, scheduling "
          f"{m['sched_s'] / work * 100 if work else 0:.1f} % of it at "
          f"{m['per_task_s'] * 1e3:.2f} ms a batch")
    print(f"one process: build {m['one_build_s']:.2f} s, of which solving "
          f"{m['one_solving_s']:.2f} s and the build's own work {m['own_s']:.2f} s")
    print(f"model: T(N) ~ {m['rest_s']:.2f} s (stages before the build) + {m['own_s']:.2f} s "
          f"(the build's own work, in the compiling process) + {work:.2f} s / N (the workers' "
          f"solves) + {m['sched_s']:.2f} s ({m['batches']} batches x "
          f"{m['per_task_s'] * 1e3:.2f} ms, the scheduler); the process builds while the "
          "workers solve, so max(own work, solves / N) is the lower figure")
    for n in MODEL_N:
        lo, hi = model_bounds(m, n)
        print(f"  N={n:>2}: {lo:.2f} to {hi:.2f} s")


if __name__ == "__main__":
    raise SystemExit(main())
