"""The 3D cell view and the report: time to build the view of the demo's plans, its size, and the report's.

Plans a job's output folder first if none is given (the demo, into a temporary folder), then times
:func:`planner.view.view_div` (median of ``--repeat`` runs) at 40 frames and the whole :func:`write_report`.
Usage: ``python benchmarks/bench_view.py [OUT_FOLDER_OF_A_PLANNED_JOB] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("folder", nargs="?")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    from planner.cli import demo_job_path
    from planner.jobs import load_job
    from planner.jobs.build import build_mandrel
    from planner.pipeline import run_job
    from planner.plan import Plan
    from planner.report import write_report
    from planner.view import view_div

    folder = Path(a.folder) if a.folder else Path(tempfile.mkdtemp()) / "demo"
    if not (folder / "plans").is_dir():
        run_job(load_job(demo_job_path()), folder, quiet=True)
    job = load_job(folder / "job.toml")
    cell, mandrel = job.build_cell(), build_mandrel(job)
    plans = [Plan.load(p.with_suffix("")) for p in sorted((folder / "plans").glob("*.npz"))]
    times, size = [], 0
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        div = view_div(plans, cell, mandrel=mandrel, placement=job.spec.mandrel.placement)
        times.append(time.perf_counter() - t0)
        size = len(div.encode())
    print(f"view of {len(plans)} plans ({sum(p.n for p in plans)} samples), 40 frames: median "
          f"{statistics.median(times):.2f} s, {size / 1e6:.2f} MB (plotly.js inlined: "
          f"{len(view_div(plans[:1], cell, frames=2).encode()) / 1e6:.2f} MB of it at least)")
    with tempfile.TemporaryDirectory() as d:
        for view in (False, True):
            t0 = time.perf_counter()
            rep = write_report(d, plans, cell, mandrel=mandrel, placement=job.spec.mandrel.placement, view=view)
            print(f"report {'with' if view else 'without'} the view: {time.perf_counter() - t0:.2f} s, "
                  f"{rep.html.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
