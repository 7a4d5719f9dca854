#!/usr/bin/env python
"""Cost of one Taichi CPU kernel launch by loop kind and thread count (microbenchmark).

For each thread count (``ti.init(cpu_max_num_threads=N)``, one subprocess each, since
``ti.init`` holds for the process) and each loop length, it times a kernel with an empty
body, a parallel for-loop over a field (x = x / 2 + 1) and the same loop serialised
(``ti.loop_config(serialize=True)``, run in the launching thread); best of 7 blocks of
300 launches, each ended by ``ti.sync()``, in microseconds per launch.

    python scripts/loop_cost.py                  # threads 1 2, lengths 2000 20000 200000

A benchmark, not a test.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time


def worker(threads: int, n: int) -> None:
    import taichi as ti

    ti.init(arch=ti.cpu, cpu_max_num_threads=threads, log_level=ti.ERROR)
    x = ti.field(ti.f32, shape=n)

    @ti.kernel
    def parallel():
        for i in range(n):
            x[i] = x[i] * 0.5 + 1.0

    @ti.kernel
    def serial():
        ti.loop_config(serialize=True)
        for i in range(n):
            x[i] = x[i] * 0.5 + 1.0

    @ti.kernel
    def empty():
        pass

    out = []
    for k in (empty, serial, parallel):
        k()
        ti.sync()
        best = float("inf")
        for _ in range(7):
            t0 = time.perf_counter()
            for _ in range(300):
                k()
            ti.sync()
            best = min(best, (time.perf_counter() - t0) / 300)
        out.append(best * 1e6)
    print("RESULT", *(f"{v:.1f}" for v in out), flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--lengths", type=int, nargs="+", default=[2000, 20000, 200000])
    ap.add_argument("--worker", type=int, nargs=2, help="internal: THREADS LENGTH")
    args = ap.parse_args()
    if args.worker:
        worker(*args.worker)
        return 0
    print("| threads | loop length | empty kernel us | serial loop us | parallel loop us |")
    print("| --- | --- | --- | --- | --- |")
    for t in args.threads:
        for n in args.lengths:
            r = subprocess.run([sys.executable, __file__, "--worker", str(t), str(n)],
                               capture_output=True, text=True, timeout=300)
            line = next((ln for ln in r.stdout.splitlines() if ln.startswith("RESULT")), None)
            cells = line.split()[1:] if line else ["failed"] * 3
            print(f"| {t} | {n:,} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
