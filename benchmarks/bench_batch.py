"""Batch throughput: the same 8 planning jobs with 1 and with 2 local worker processes.

Each job is a real one of about the same size (Y-shape of radius 48 ... 51.5 mm, one 45 deg A->B course,
NLP decomposition, exports and report). Prints the wall
time of each batch, jobs/min, the speed-up 2 vs 1 worker and the median per-job time inside the workers.
Usage: ``python benchmarks/bench_batch.py [--jobs 8] [--courses 1]``.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

JOB = """name = "bench{i}"
[mandrel]
kind = "yshape"
radius = {radius}
[[plies]]
angle = 45
branches = ["A", "B"]
first_course = {first}
courses = {courses}
step = 5
[decomposition]
method = "nlp"
[timing]
layup_speed = 50
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=8)
    ap.add_argument("--courses", type=int, default=1)
    a = ap.parse_args()
    from planner.batch import run_batch

    root = Path(tempfile.mkdtemp(prefix="coafp-bench-batch-"))
    try:
        jobs = []
        for i in range(a.jobs):
            p = root / f"bench{i}.toml"
            p.write_text(JOB.format(i=i, radius=48 + 0.5 * i, first=1, courses=a.courses))
            jobs.append(p)
        walls = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            res = run_batch(jobs, root / f"out{workers}", workers=workers)
            walls[workers] = time.perf_counter() - t0
            per_job = [o.seconds for o in res.outcomes]
            print(f"workers={workers}: {walls[workers]:.1f} s for {len(jobs)} jobs "
                  f"({60 * len(jobs) / walls[workers]:.1f} jobs/min), per-job median {statistics.median(per_job):.2f} s, "
                  f"status {sorted({o.status for o in res.outcomes})}")
        print(f"speed-up 2 vs 1 worker: {walls[1] / walls[2]:.2f}x (target >= 1.8x)")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
