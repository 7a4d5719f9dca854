#!/usr/bin/env python
"""Physics-only steps per second of the MSM -> CDM step, across sizes, backends and precisions.

For each procedural mesh size, each Taichi backend that starts on this machine, f32/f64
and, on the CPU backend, each schedule of the step (``solver.schedule``: serial edge
loops, split halves on two threads or parallel vertex gathers; other backends run the
parallel one), one subprocess (one ``ti.init`` per process) builds a
:class:`taichi_diaphragm.Simulation`
with the ``quiet_breathing`` preset (2 muscle + 5 tendon relaxations), steps it a few
times (compilation and warm-up excluded), then times blocks of ``Simulation.step(n)``
ended by ``ti.sync()``; the median of the repeats is reported with the min-max spread.
The same run measures the plain NumPy step (``taichi_diaphragm.reference``) as the
baseline, a relaxation sweep at one size, a per-kernel profile, the agreement of the
backends, precisions and schedules on positions, the memory of the solver's fields and
the process peak RSS, the memory bandwidth with the floor it puts on steps per second,
and which schedule ``auto`` picks at each size against which one was faster. That last
comparison is a duel (:func:`duel`): the CPU schedules in one process per size and
precision, their timed blocks alternating (``--duel-rounds``), because the rows' own
processes run minutes apart on a noisy machine.

    python scripts/bench.py                      # all sizes, about 5-10 minutes on 2 cores
    python scripts/bench.py --quick              # 2k and 7k only
    python scripts/bench.py --update-docs        # also rewrite the section in docs/benchmarks.md
    python scripts/bench.py --threads 1 2 --sizes 2000 3500 7000 15000 60000 --rounds 4 \
        --update-docs                            # CPU threads by mesh size only (own section)

These are benchmarks, not tests: nothing here asserts a speed.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import datetime
import json
import math
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SIZES = [2000, 3500, 7000, 15000, 60000, 250000, 1000000]
QUICK_SIZES = [2000, 7000]
ARCHES = ["cpu", "cuda", "vulkan", "opengl", "metal"]
SECTION = "## Physics steps (`scripts/bench.py`)"
SECTION_GPU = "## Physics steps on a GPU (`scripts/device_bench.sh`)"
SECTION_THREADS = "## CPU threads by mesh size (`scripts/bench.py --threads`)"
NS_FORMULA = "ns per edge-iteration = time per step / (edges x (Jacobi sweeps + 1))"
#: targets of the performance issue (2 cores, 7 relaxations, f32)
TARGET_STEPS_7K = 2000.0
TARGET_STEPS_1M = 10.0
TARGET_BYTES_PER_VERTEX = 200.0
#: ... and on a GPU (7 relaxations, f32)
TARGET_STEPS_GPU_1M = 1000.0
#: schedules within this fraction of the fastest are a tie with it (the noise here)
TIE = 0.05


# ============================================================================ helpers
def machine() -> dict:
    cpu = "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = None
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemTotal"):
                mem = round(int(line.split()[1]) / 2 ** 20, 1)
    except OSError:
        pass
    try:
        import taichi  # noqa: F401  (version only; no ti.init here)
        tver = ".".join(str(v) for v in taichi.__version__)
    except Exception:  # noqa: BLE001
        tver = "?"
    git = {}
    try:
        run = lambda *a: subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True,  # noqa: E731
                                        text=True, timeout=20).stdout.rstrip("\n")
        git = {"head": run("rev-parse", "--short", "HEAD").strip(),
               "modified": [ln[3:] for ln in run("status", "--porcelain").splitlines()
                            if ln[:2].strip() and not ln.startswith("??")]}
    except Exception:  # noqa: BLE001
        pass
    return {"cpu": cpu, "logical_cpus": os.cpu_count(), "mem_gib": mem, "git": git,
            "os": f"{platform.system()} {platform.release()}", "python": platform.python_version(),
            "numpy": np.__version__, "taichi": tver, "gpus": machine_gpus(),
            "date": datetime.date.today().isoformat()}


def machine_gpus() -> list[str]:
    """The NVIDIA GPUs that ``nvidia-smi`` lists ("name, memory, driver"), or none."""
    try:
        r = subprocess.run(["nvidia-smi", "--query-gpu=name,memory.total,driver_version",
                            "--format=csv,noheader"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return []
    return [ln.strip() for ln in r.stdout.splitlines() if ln.strip()] if r.returncode == 0 else []


def rss_mib() -> dict:
    """Current and peak resident set size of this process (MiB), from /proc/self/status."""
    out = {}
    try:
        for line in open("/proc/self/status"):
            if line.startswith(("VmRSS", "VmHWM")):
                k, v = line.split(":")
                out["rss" if k == "VmRSS" else "peak_rss"] = int(v.split()[0]) / 1024
    except OSError:
        pass
    return out


def stats(samples) -> dict:
    a = np.asarray(samples, float)
    q1, med, q3 = np.percentile(a, [25, 50, 75])
    return {"median": float(med), "min": float(a.min()), "max": float(a.max()),
            "q1": float(q1), "q3": float(q3), "n": int(len(a))}


def n_sweeps(n_muscle: int, n_tendon: int) -> int:
    """Jacobi sweeps (passes) per step: max of the two tissue counts."""
    return max(n_muscle, n_tendon)


# ====================================================================== bandwidth
def _chunks(n, k):
    b = np.linspace(0, n, k + 1).astype(int)
    return list(zip(b[:-1], b[1:]))


def measure_bandwidth(big_mib: int = 1024, small_kib: int = 512, threads=(1, 2)) -> dict:
    """Copy and triad bandwidth (GB/s, 1e9 B/s) of NumPy float64 arrays.

    Bytes counted: copy 2 x array (read + write), triad a = b + s c 3 x array (the
    product goes through an L2-sized scratch, so it costs no memory traffic); write
    allocation is not counted. ``big``: arrays of ``big_mib`` MiB each (the machine
    reports a large L3, so they are made much larger than it); ``small``: arrays of
    ``small_kib`` KiB, repeated (L2-resident). With 2 threads each works on its half
    (NumPy releases the GIL in these loops).
    """
    res = {"big_array_mib": big_mib, "small_array_kib": small_kib, "bytes_note":
           "copy counts 2 x array bytes, triad 3 x; write-allocate not counted"}
    pool = cf.ThreadPoolExecutor(max(threads))

    def run(kind, n, reps, nthreads, arrs):
        a, b, c = arrs
        parts = _chunks(n, nthreads)
        CH = 32768

        def work(lo, hi):
            scratch = np.empty(CH)
            for _ in range(reps):
                if kind == "copy":
                    np.copyto(a[lo:hi], b[lo:hi])
                else:
                    for s in range(lo, hi, CH):
                        e = min(s + CH, hi)
                        np.multiply(c[s:e], 3.0, out=scratch[:e - s])
                        np.add(scratch[:e - s], b[s:e], out=a[s:e])

        t0 = time.perf_counter()
        list(pool.map(lambda p: work(*p), parts))
        return time.perf_counter() - t0

    for label, nbytes, reps, trials in (("big", big_mib * 2 ** 20, 1, 5),
                                         ("small", small_kib * 2 ** 10, 400, 7)):
        n = nbytes // 8
        arrs = [np.ones(n), np.full(n, 2.0), np.full(n, 0.5)]
        for nt in threads:
            for kind, mult in (("copy", 2), ("triad", 3)):
                run(kind, n, reps, nt, arrs)  # warm (first touch, page faults)
                ts = [run(kind, n, reps, nt, arrs) for _ in range(trials)]
                gbs = mult * nbytes * reps / min(ts) / 1e9
                res[f"{label}_{kind}_{nt}t_gbs"] = round(gbs, 2)
        del arrs
    pool.shutdown()
    res["dram_gbs"] = max(v for k, v in res.items() if k.startswith("big_") and k.endswith("gbs"))
    res["cache_gbs"] = max(v for k, v in res.items() if k.startswith("small_") and k.endswith("gbs"))
    return res


def bytes_per_step(n_vertices: int, n_edges: int, sweeps: int, fbytes: int,
                   n_links: int = 0, n_columns: int = 0, schedule: str = "parallel") -> dict:
    """Estimated memory traffic of one Simulation.step (XPBD constraints, the default),
    counting every field a kernel streams through once and neighbour accesses (x[j], v[j],
    inv_mass[j], dx[j]) as cache hits (the mesh is ordered ring by ring, so neighbours are
    close in memory). f = float bytes, p = 4f (a point: x, x_prev, v, x_pred, dx and dx2
    have four lanes, taichi_diaphragm/fields.py), i = 4 (int), u = the serial and split
    schedules' vertex index in their edge list, 2 under 65,536 vertices, else 4.

    parallel (per-vertex gathers, each edge seen from both ends):
      per vertex: integrate_vertices 5p + 10f + 2i (reads x, x_prev, v, x_rest,
      load_normal, load_caudal, mass, inv_mass, support_area, region, adj_ptr; writes
      x_prev, x_pred); each sweep 2p + f + i (src, inv_mass, adj_ptr; writes dst); the
      velocity 2p (x_prev; writes v), or 4p for finalize_step after an even count;
      per edge: forces 2 (2i + 2f) (adj_edge, adj_other, edge_rest, edge_inv_geom), each
      sweep 2 (2i + 4f) (also lambda read and written), health 2 (2i + f)/10.
    serial (edge loops that add to both ends, then vertex loops):
      per vertex: the prediction (predict_vertices) 6p + 10f + i (as above without v,
      which is (x - x_prev) / dt here, with dx read and cleared instead of adj_ptr,
      writing x in place), each sweep 4p + f (x and dx read and written, inv_mass), no
      velocity pass;
      per edge: forces 2u + 2f (edge_ends, edge_rest, edge_inv_geom), each sweep
      2u + 4f, health (2u + f)/10.
    split: as serial, plus the second accumulator dx2 read and cleared per vertex in the
      prediction and in each sweep, 2p each (the phase counters are a few bytes).
    All: the health check every 10 steps per vertex (3p + 9f + i)/10 (measure_health
    reads x; the backup reads x and x_prev and writes x, x_prev and v into NumPy); the
    through-thickness element (solver.through_thickness, each sweep) per link 2u + 4f
    (ends, edge_rest, edge_inv_geom, lambda read and written; u = 4 on the parallel
    schedule, whose element keeps its own i32 ends), per column 4i + 3f (vertices, V0,
    lambda).
    """
    f, i = fbytes, 4
    p = 4 * f
    u = 2 if schedule != "parallel" and n_vertices < 1 << 16 else 4
    health = (3 * p + 9 * f + i) / 10
    if schedule == "parallel":
        ends, u = 2, 4   # edge terms computed per end; the adjacency is i32
        per_vertex_fixed = (5 * p + 10 * f + 2 * i) + health
        per_vertex_sweep = 2 * p + f + i
        velocity = 2 * p if sweeps % 2 else 4 * p
    else:
        ends = 1
        extra = 2 * p if schedule == "split" else 0   # dx2 read and cleared
        per_vertex_fixed = (6 * p + 10 * f + i) + extra + health
        per_vertex_sweep = 4 * p + f + extra
        velocity = 0
    per_edge_force = ends * (2 * u + 2 * f) + ends * (2 * u + f) / 10
    per_edge_sweep = ends * (2 * u + 4 * f)
    per_link_sweep, per_column_sweep = 2 * u + 4 * f, 4 * i + 3 * f
    total = (n_vertices * (per_vertex_fixed + sweeps * per_vertex_sweep + velocity)
             + n_edges * (per_edge_force + sweeps * per_edge_sweep)
             + sweeps * (n_links * per_link_sweep + n_columns * per_column_sweep))
    return {"bytes_per_step": total, "per_vertex_fixed": per_vertex_fixed,
            "per_vertex_sweep": per_vertex_sweep, "per_edge_force_pass": per_edge_force,
            "per_edge_iteration": per_edge_sweep, "per_link_sweep": per_link_sweep,
            "per_column_sweep": per_column_sweep}


# ========================================================================= meshes
def model_to_npz(model, path: Path) -> None:
    d = {}
    for fld in dataclasses.fields(model):
        d[fld.name] = np.asarray(getattr(model, fld.name))
    np.savez(path, **d)


def model_from_npz(path: Path):
    from taichi_diaphragm.model import Model

    z = np.load(path)
    kw = {k: z[k] for k in z.files}
    kw["loaded_area_mm2"] = float(kw["loaded_area_mm2"])
    kw["thickness_mm"] = float(kw["thickness_mm"])
    kw["pressures"] = str(kw["pressures"])
    kw["n_membrane_edges"] = int(kw["n_membrane_edges"])
    return Model(**kw)


def prepare_mesh(n: int, link_max: int, cache: Path, log) -> dict:
    """Generate the procedural mesh, build the model and the stability report once."""
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.stability import time_step_report

    link = n <= link_max
    t0 = time.perf_counter()
    mesh = generate_diaphragm(n, link=link)
    t1 = time.perf_counter()
    model = build_model(mesh)
    t2 = time.perf_counter()
    params = load_preset("quiet_breathing")
    rep = time_step_report(model, params)
    dt = rep.stable_dt()
    rep = dataclasses.replace(rep, dt=dt)
    path = cache / f"model_{n}.npz"
    model_to_npz(model, path)
    info = {"requested": n, "vertices": model.n_vertices, "edges": model.n_edges,
            "faces": int(len(model.faces)), "linked": link, "n_links": int(model.edge_is_link.sum()),
            "n_columns": int(len(model.columns)),
            "dt": dt, "stability": dataclasses.asdict(rep), "model_path": str(path),
            "generate_s": round(t1 - t0, 2), "build_model_s": round(t2 - t1, 2)}
    log(f"  mesh {n}: {model.n_vertices} vertices, {model.n_edges} edges, "
        f"{'linked' if link else 'NOT linked (link=False)'}, dt {dt:g} s, "
        f"generated in {t1 - t0:.1f} s + model {t2 - t1:.1f} s")
    return info


# ========================================================================= worker
def field_bytes(*holders) -> dict:
    """Bytes of every Taichi field of the solver and of the other ``holders`` (the
    through-thickness element), count x element bytes; a field that two hold (the serial
    solver's edge list, which the element reads for its links) counts once."""
    from taichi.lang.field import Field
    from taichi.lang.matrix import MatrixField
    from taichi.lang.util import to_numpy_type

    out, seen = {}, set()
    for name, f in ((n, f) for h in holders if h is not None for n, f in vars(h).items()):
        if isinstance(f, Field) and id(f) not in seen:
            seen.add(id(f))
            count = int(np.prod(f.shape)) if f.shape else 1
            elems = 1
            if isinstance(f, MatrixField):
                elems = f.n * f.m
            out[name] = count * elems * np.dtype(to_numpy_type(f.dtype)).itemsize
    return out


def time_blocks(step, sync, block_s: float, repeats: int, multiple: int = 10) -> dict:
    """Median/spread of seconds per step over ``repeats`` blocks of ``n`` steps (``n`` a
    multiple of ``multiple`` so that every block holds the same number of health checks)."""
    t0 = time.perf_counter()
    step(multiple)
    sync()
    one = (time.perf_counter() - t0) / multiple
    n = max(multiple, int(math.ceil(block_s / max(one, 1e-9) / multiple)) * multiple)
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        step(n)
        sync()
        per.append((time.perf_counter() - t0) / n)
    s = stats(per)
    s["steps_per_block"] = n
    return s


def profile_kernels(sim, ti, steps: int) -> dict:
    """Where a step's time goes: every Taichi kernel of the Solver and of the
    through-thickness element is wrapped (on the instance, so nothing is recompiled) to
    end with ``ti.sync()`` and add its wall time to a per-kernel total while ``sim.step``
    runs ``steps`` steps; the rest is Python (control, transform upload, health-check
    copies, launch overhead). It discovers the kernels by inspection, so it follows the
    solver as it changes. Seconds per step."""
    owners = {}
    for obj in (sim.solver, sim.through_thickness_element()):
        if obj is not None:
            owners.update({n: obj for klass in type(obj).__mro__
                           for n, v in vars(klass).items()
                           if getattr(v, "_is_wrapped_kernel", False)})
    names = list(owners)
    totals = {n: 0.0 for n in names}
    calls = {n: 0 for n in names}
    for n in names:
        s = owners[n]
        orig = getattr(s, n)

        def wrapper(*a, _orig=orig, _n=n, **k):
            t0 = time.perf_counter()
            r = _orig(*a, **k)
            ti.sync()
            totals[_n] += time.perf_counter() - t0
            calls[_n] += 1
            return r
        setattr(s, n, wrapper)

    @ti.kernel
    def empty():
        pass

    try:
        sim.reset()
        sim.step(10)
        for n in names:
            totals[n], calls[n] = 0.0, 0
        t0 = time.perf_counter()
        sim.step(steps)
        ti.sync()
        total = time.perf_counter() - t0
    finally:
        for n in names:
            delattr(owners[n], n)
        sim.reset()
    empty()
    ti.sync()
    t0 = time.perf_counter()
    for _ in range(200):
        empty()
    ti.sync()
    out = {"kernels": {n: {"s_per_step": totals[n] / steps, "calls_per_step": calls[n] / steps}
                       for n in names if calls[n]},
           "step_s": total / steps, "empty_kernel_launch_s": (time.perf_counter() - t0) / 200}
    out["python_and_rest_s"] = out["step_s"] - sum(v["s_per_step"] for v in out["kernels"].values())
    return out


def worker(spec: dict) -> dict:
    """One backend, one precision, one size: everything measured in this process."""
    import taichi_diaphragm.sim as simmod
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.stability import StabilityReport

    res = {"arch": spec["arch"], "precision": spec["precision"], "size": spec["size"]}
    model = model_from_npz(Path(spec["model_path"]))
    params = load_preset("quiet_breathing")
    params.solver.dt = spec["dt"]
    params.solver.schedule = spec.get("schedule", "auto")
    params.breathing.instant_change = True
    # the stability bound was computed once in the parent (eigsh takes ~10 s at 1M)
    rep = StabilityReport(**spec["stability"])
    simmod.check_time_step = lambda *a, **k: rep
    if spec["arch"] == "numpy":
        from taichi_diaphragm.reference import ReferenceSimulation

        ref = ReferenceSimulation(model, params)
        ref.step()

        def step(n):
            for _ in range(n):
                ref.step()
        res["timing"] = time_blocks(step, lambda: None, spec["block_s"], spec["repeats"], 1)
        res["mem"] = rss_mib()
        if spec.get("check_steps"):
            ref = ReferenceSimulation(model, params)
            for _ in range(spec["check_steps"]):
                ref.step()
            np.save(spec["positions_out"], ref.x)
        return res

    if spec.get("duel"):
        return dict(res, duel=duel(model, params, spec))
    t0 = time.perf_counter()
    if spec.get("threads") is not None:
        from taichi_diaphragm.backend import init_backend

        # the Simulation's own init_backend call below then finds this backend running
        init_backend(spec["arch"], spec["precision"], quiet=True, threads=int(spec["threads"]))
    sim = simmod.Simulation(model, params, arch=spec["arch"], precision=spec["precision"])
    import taichi as ti

    from taichi_diaphragm.backend import current_threads
    res["backend_in_use"] = sim.backend
    res["schedule_in_use"] = sim.schedule
    res["threads_in_use"] = current_threads()
    res["mem_after_init"] = rss_mib()
    sim.step(12)            # compiles every kernel of a step and the health check
    ti.sync()
    res["setup_and_compile_s"] = round(time.perf_counter() - t0, 2)
    res["through_thickness"] = sim.through_thickness_element() is not None
    res["through_sweep"] = sim.through_thickness_sweep
    fb = field_bytes(sim.solver, sim.through_thickness_element())
    res["field_bytes"] = fb
    res["field_bytes_per_vertex"] = sum(fb.values()) / model.n_vertices
    tm, tt = params.tissues.muscle.relaxations, params.tissues.tendon.relaxations
    res["relaxations"] = {"muscle": tm, "tendon": tt, "sweeps": n_sweeps(tm, tt)}
    res["timing"] = time_blocks(sim.step, ti.sync, spec["block_s"], spec["repeats"])
    res["mem"] = rss_mib()
    if spec.get("check_steps"):
        sim.reset()
        sim.step(spec["check_steps"])
        ti.sync()
        np.save(spec["positions_out"], sim.positions())
    if spec.get("profile"):
        one = res["timing"]["median"]
        res["profile"] = profile_kernels(sim, ti, steps=max(10, int(round(1.0 / one / 10)) * 10))
    if spec.get("sweep"):
        sweep = []
        for k in spec["sweep"]:
            p2 = load_preset("quiet_breathing")
            p2.solver.dt = spec["dt"]
            p2.solver.schedule = params.solver.schedule
            p2.breathing.instant_change = True
            p2.tissues.muscle.relaxations = k
            p2.tissues.tendon.relaxations = k
            sim.set_params(p2)
            sim.reset()
            resets = [0]

            def step(n):
                # few relaxations leave the soft springs to stretch without bound under the
                # load (k = 0 runs away within ~1.5 s): the count of restarts is recorded
                resets[0] += step_restarting(sim, n)
            step(12)
            ti.sync()
            t = time_blocks(step, ti.sync, spec["block_s"], spec["repeats"])
            sweep.append({"muscle": k, "tendon": k, "sweeps": k, "timing": t,
                          "diverged_and_reset": resets[0]})
        res["sweep"] = sweep
    return res


def step_restarting(sim, n: int) -> int:
    """``n`` steps of ``sim``, 10 at a time; a run that diverges restarts from rest and
    goes on, so the work per step stays the same. Returns the number of restarts."""
    from taichi_diaphragm.stability import SimulationDiverged

    done = restarts = 0
    while done < n:
        k = min(n - done, 10)
        try:
            sim.step(k)
        except SimulationDiverged:
            sim.reset()
            restarts += 1
        done += k
    return restarts


def duel(model, params, spec: dict) -> dict:
    """The schedules ``spec["duel"]`` on one model in one process, their timed blocks
    alternating over ``spec["duel_rounds"]`` rounds of ``spec["duel_block_s"]`` seconds
    each (short, so that a burst of the machine's noise falls on all of them), so that
    all see the same machine noise (the per-row runs each have a process, and a time, of their own): per
    schedule, the median and spread of seconds per step over its blocks. A run that
    diverges is restarted from rest, so the work per step stays the same."""
    import copy

    import taichi as ti

    import taichi_diaphragm.sim as simmod

    sims = {}
    for sched in spec["duel"]:
        p = copy.deepcopy(params)
        p.solver.schedule = sched
        sims[sched] = simmod.Simulation(model, p, arch=spec["arch"],
                                        precision=spec["precision"])

    one = {}
    for sched, sim in sims.items():
        step_restarting(sim, 12)          # compiles every kernel of a step and the health check
        ti.sync()
        t0 = time.perf_counter()
        step_restarting(sim, 10)
        ti.sync()
        one[sched] = (time.perf_counter() - t0) / 10
    per = {sched: [] for sched in sims}
    for rnd in range(spec["duel_rounds"]):
        order = list(sims) if rnd % 2 == 0 else list(sims)[::-1]
        for sched in order:
            n = max(10, int(math.ceil(spec["duel_block_s"] / max(one[sched], 1e-9) / 10)) * 10)
            t0 = time.perf_counter()
            step_restarting(sims[sched], n)
            ti.sync()
            per[sched].append((time.perf_counter() - t0) / n)
    return {sched: stats(v) for sched, v in per.items()}


def worker_main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    try:
        res = worker(spec)
    except Exception as exc:  # noqa: BLE001
        import traceback

        res = {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()[-3000:]}
    Path(spec["result_out"]).write_text(json.dumps(res))
    return 0


def probe_main(arch: str) -> int:
    """Runs in a fresh process: start ``arch`` (trace log, for the device name), run a kernel."""
    import taichi as ti

    ti.init(arch=getattr(ti, arch), log_level=ti.TRACE)
    got = str(ti.lang.impl.current_cfg().arch).split(".")[-1]
    x = ti.field(ti.f32, shape=8)

    @ti.kernel
    def k():
        for i in x:
            x[i] = i * 0.5

    k()
    ok = abs(float(x.to_numpy().sum()) - 14.0) < 1e-6
    print("PROBE", got, ok, flush=True)
    if ok and arch != "cpu":
        ti.set_logging_level(ti.ERROR)
        for mib in (512, 128, 32):  # some Vulkan drivers refuse the larger buffers
            try:
                print("BANDWIDTH", device_bandwidth_gbs(ti, mib), mib, flush=True)
                break
            except RuntimeError:
                pass
    return 0


def device_bandwidth_gbs(ti, mib: int, trials: int = 7) -> float:
    """Copy bandwidth (GB/s, 1e9 B/s) of the started backend's own memory: a kernel copying
    one f32 field of ``mib`` MiB into another, best of ``trials`` ended by ``ti.sync()``;
    2 x the field's bytes counted (read + write). On a GPU it is the floor's bandwidth,
    which the host's (:func:`measure_bandwidth`) is not."""
    n = mib * 2 ** 20 // 4
    a, b = ti.ndarray(ti.f32, shape=n), ti.ndarray(ti.f32, shape=n)  # buffers of their own

    def copy(a, b):
        for i in range(a.shape[0]):
            a[i] = b[i]

    # annotations as objects: this module's are strings (from __future__ import annotations)
    arr = ti.types.ndarray(dtype=ti.f32, ndim=1)
    copy.__annotations__ = {"a": arr, "b": arr}
    copy = ti.kernel(copy)

    copy(a, b)  # compile, first touch
    ti.sync()
    best = math.inf
    for _ in range(trials):
        t0 = time.perf_counter()
        copy(a, b)
        ti.sync()
        best = min(best, time.perf_counter() - t0)
    return round(2 * n * 4 / best / 1e9, 1)


def probe_backend(arch: str, timeout: float = 120) -> dict:
    """Start ``arch`` in a fresh process; report whether it ran there (not a CPU fallback)."""
    try:
        r = subprocess.run([sys.executable, __file__, "--probe", arch], capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"arch": arch, "available": False, "why": f"timed out after {timeout:.0f} s"}
    out = r.stdout + r.stderr
    m = re.search(r"PROBE (\w+) (True|False)", out)
    if r.returncode < 0:
        return {"arch": arch, "available": False, "why": f"crashed (signal {-r.returncode})"}
    if not m:
        lines = [ln for ln in out.splitlines() if ln.strip() and not ln.startswith("[")]
        err = [ln for ln in lines if re.search(r"Error|error", ln)] or lines[-1:] or ["no output"]
        return {"arch": arch, "available": False, "why": f"failed: {err[-1].strip()[:200]}"}
    got, ok = m.group(1), m.group(2) == "True"
    bw = re.search(r"BANDWIDTH ([0-9.]+) ([0-9]+)", out)
    want = {"cpu": "x64"}.get(arch, arch)
    if got != want and not (arch == "cpu" and got in ("x64", "arm64")):
        return {"arch": arch, "available": False, "why": f"not available (Taichi fell back to {got})"}
    info = {"arch": arch, "available": ok, "taichi_arch": got}
    if not ok:
        info["why"] = "kernel gave a wrong result"
    if bw:
        info["bandwidth_gbs"], info["bandwidth_field_mib"] = float(bw.group(1)), int(bw.group(2))
    dev = re.search(r'Vulkan Device "([^"]+)"', out) or re.search(r"Found Vulkan Device 0 \(([^)]*\))", out)
    if dev:
        info["device"] = dev.group(1)
    elif arch == "cuda" and machine_gpus():
        info["device"] = machine_gpus()[0]
    software = False
    if arch == "cpu":
        info["device"] = machine()["cpu"]
    elif re.search(r"llvmpipe|lavapipe|swiftshader|softpipe", info.get("device", "") + out, re.I):
        software = True
    info["software"] = software or arch == "cpu"
    info["label"] = (arch if arch == "cpu" else
                     f"{arch} (software: {info.get('device', 'CPU rasteriser')})" if software
                     else f"{arch} ({info['device']})" if info.get("device") else arch)
    return info


def is_hardware_gpu(backend: dict) -> bool:
    """Whether a probed backend started on a GPU, not the CPU or a CPU rasteriser."""
    return backend["available"] and not backend.get("software", True)


def run_worker_in_time(spec: dict, tmp: Path, args, t0: float) -> dict:
    """:func:`run_worker`, or an error row once ``--deadline-s`` has passed since ``t0``
    (the time box ends no worker: each has ``--worker-timeout``), so that a run on a
    lent machine always writes its JSON."""
    if args.deadline_s and time.perf_counter() - t0 > args.deadline_s:
        return {"arch": spec["arch"], "precision": spec["precision"], "size": spec["size"],
                "threads": spec.get("threads"),
                "error": f"skipped: the run's time box (--deadline-s {args.deadline_s:g}) "
                         "was spent"}
    return run_worker(spec, tmp, args.worker_timeout)


def run_worker(spec: dict, tmp: Path, timeout: float) -> dict:
    what = "duel" if spec.get("duel") else spec.get("schedule", "auto")
    tag = f"{spec['arch']}_{spec['precision']}_{spec['size']}_{spec.get('threads', 'default')}_{what}"
    spec = dict(spec, result_out=str(tmp / f"res_{tag}.json"))
    sp = tmp / f"spec_{tag}.json"
    sp.write_text(json.dumps(spec))
    t0 = time.perf_counter()
    try:
        r = subprocess.run([sys.executable, __file__, "--worker", str(sp)], capture_output=True,
                           text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"arch": spec["arch"], "precision": spec["precision"], "size": spec["size"],
                "threads": spec.get("threads"),
                "error": f"timed out after {timeout:.0f} s (time box)"}
    out = Path(spec["result_out"])
    if not out.is_file():
        return {"arch": spec["arch"], "precision": spec["precision"], "size": spec["size"],
                "threads": spec.get("threads"),
                "error": f"worker exited {r.returncode}: {r.stderr.strip()[-300:]}"}
    res = json.loads(out.read_text())
    res.update(arch=spec["arch"], precision=spec["precision"], size=spec["size"],
               threads=spec.get("threads"), wall_s=round(time.perf_counter() - t0, 1))
    return res


# ========================================================================= report
def fmt(x, digits=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if abs(x) >= 100:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def markdown(R: dict) -> str:
    mach, bw = R["machine"], R["bandwidth"]
    L = []
    backends = [b for b in R["backends"] if b["available"]]
    absent = [f"{b['arch']} ({b['why']})" for b in R["backends"] if not b["available"]]
    L.append(provenance(mach, "scripts/bench.py", R["argv"]))
    L.append("")
    L.append("Backends that started: " + ", ".join(b["label"] for b in backends)
             + ". Not available: " + (", ".join(absent) or "none") + ".")
    L.append("")
    L.append("Setup: the procedural mesh (`generate_diaphragm`); the `quiet_breathing` preset, "
             "2 muscle + 5 tendon relaxations, which is 5 Jacobi sweeps a step (a sweep relaxes "
             "every tissue whose count is not yet reached); `Simulation.step(n)` timed in blocks "
             "ended by `ti.sync()`, after 12 warm-up steps (compilation excluded); "
             "median of the repeats, spread min-max. Each row runs in its own process. "
             "`dt` is the preset's 0.005 s, lowered to 0.9 x the stability bound on the finer "
             "meshes (the added mass is shared over more, lighter vertices); work per step does "
             "not depend on `dt`. Meshes above "
             f"{R['args']['link_max']:,} vertices are generated with `link=False` (no sheet links, "
             "about 3 edges per vertex instead of about 4.5), because linking them takes too long. "
             "On the linked meshes each sweep includes the serial through-thickness sweep over "
             "the links and the link columns (`solver.through_thickness`, the default), in "
             "the NumPy baseline too (a Python loop there).")
    L.append("")
    L.append(f"- {NS_FORMULA}.")
    L.append("- bytes/vertex: the Taichi fields of the solver and of the through-thickness "
             "element (sum of count x element bytes) over the vertex count; peak RSS is the "
             "whole process (Python, Taichi runtime, the NumPy model).")
    tm = R["traffic_model"]

    def traffic(sc):
        a, b = tm[sc]["f32"], tm[sc]["f64"]
        return (f"{sc}: per edge-iteration {a['per_edge_iteration']:.0f} B (f32) / "
                f"{b['per_edge_iteration']:.0f} B (f64), per edge in the force pass "
                f"{a['per_edge_force_pass']:.0f} / {b['per_edge_force_pass']:.0f} B, per vertex "
                f"{a['per_vertex_fixed']:.0f} / {b['per_vertex_fixed']:.0f} B fixed plus "
                f"{a['per_vertex_sweep']:.0f} / {b['per_vertex_sweep']:.0f} B a sweep")
    L.append("- floor: estimated bytes moved per step / measured bandwidth (DRAM: "
             f"{bw['dram_gbs']} GB/s, arrays of {bw['big_array_mib']} MiB; cache: "
             f"{bw['cache_gbs']} GB/s, arrays of {bw['small_array_kib']} KiB; best of copy and "
             f"triad, 1 or 2 threads). "
             + "; ".join(traffic(sc) for sc in ("parallel", "serial", "split") if sc in tm)
             + "; all: per "
             f"link {tm['serial']['f32']['per_link_sweep']:.0f} / "
             f"{tm['serial']['f64']['per_link_sweep']:.0f} B and per column "
             f"{tm['serial']['f32']['per_column_sweep']:.0f} / "
             f"{tm['serial']['f64']['per_column_sweep']:.0f} B a sweep; positions and "
             "accumulators as points of four lanes; the serial and split figures with "
             "2-byte edge ends (meshes under 65,536 vertices; 4 above); neighbour "
             "accesses counted as cache hits. A step whose working set fits in the caches "
             "is bounded by the cache figure, not the DRAM one."
             + device_bandwidth_note(R["backends"]))
    L.append("- schedule (`solver.schedule`): serial runs each pass as loops over the edges "
             "on one thread, each edge once, and a block of up to 10 steps in one launch "
             "(`scripts/bench_block.py`); split runs each half of every loop on a "
             "thread of its own, the two meeting after each loop, and a block in one "
             "launch; parallel gathers per vertex on every thread, one launch a pass. "
             "Other backends than the CPU run the parallel one. The through-thickness "
             "sweep is one serial loop, except on a hardware GPU, where it runs one parallel "
             "loop per colour in one launch (marked \"coloured sweep\"; `scripts/bench_sweep.py`).")
    L.append("")
    L.append("| vertices | edges | links | backend | prec | schedule | steps/s | spread (min-max) "
             "| ms/step | ns/edge-iter | NumPy steps/s | vs NumPy | fields B/vertex "
             "| peak RSS MiB | DRAM floor steps/s | cache floor steps/s |")
    L.append("| " + " | ".join(["---"] * 16) + " |")
    for r in R["runs"]:
        m = R["meshes"][str(r["size"])]
        lab = next((b["label"] for b in R["backends"] if b["arch"] == r["arch"]), r["arch"])
        if "error" in r:
            L.append(f"| {m['vertices']:,} | {m['edges']:,} | {'yes' if m['linked'] else 'no'} | "
                     f"{lab} | {r['precision']} | {r['schedule']} | {r['error'][:110]} |"
                     + " |" * 9)
            continue
        t = r["timing"]
        sps = 1 / t["median"]
        npy = R["numpy"].get(str(r["size"]))
        npy_sps = 1 / npy["timing"]["median"] if npy and "timing" in npy else None
        sched = r["schedule"] + (" (coloured sweep)" if r.get("through_sweep") == "coloured"
                                 else "")
        L.append(f"| {m['vertices']:,} | {m['edges']:,} | {'yes' if m['linked'] else 'no'} | {lab} | "
                 f"{r['precision']} | {sched} | {fmt(sps)} | {fmt(1 / t['max'])}-{fmt(1 / t['min'])} | "
                 f"{t['median'] * 1e3:.3g} | {fmt(r['ns_per_edge_iteration'])} | {fmt(npy_sps)} | "
                 f"{fmt(sps / npy_sps) + 'x' if npy_sps else '-'} | {r['field_bytes_per_vertex']:.0f} | "
                 f"{r['mem']['peak_rss']:.0f} | {fmt(r['floor_dram_steps_per_s'])} | "
                 f"{fmt(r['floor_cache_steps_per_s'])} |")
    # auto
    if R.get("auto"):
        L.append("")
        scheds = [sc for sc in ("serial", "split", "parallel")
                  if any(sc in a["steps_per_s"] for a in R["auto"])]
        duel_note = (f"measured against each other in one process per size and precision, "
                     f"their timed blocks alternating over {R.get('duel_rounds')} rounds so "
                     f"that all see the same noise (median per schedule; the rows above "
                     f"each ran in a process of their own)"
                     if any(a.get("source") == "duel" for a in R["auto"])
                     else "from the rows above")
        L.append(f"The schedules on the CPU backend, {duel_note}, and what "
                 "`solver.schedule: auto` picks (serial up to `sim.SERIAL_MAX_VERTICES` "
                 "vertices, split above):")
        L.append("")
        L.append("| vertices | prec | " + " | ".join(f"{sc} steps/s" for sc in scheds)
                 + f" | fastest (a tie within {TIE:.0%}) | auto picks |")
        L.append("| --- | --- | " + "--- | " * len(scheds) + "--- | --- |")
        for a in R["auto"]:
            t = a["steps_per_s"]
            best = max(t.values())
            near = [sc for sc in scheds if sc in t and t[sc] >= best / (1.0 + TIE)]
            a["fastest"] = near[0] if len(near) == 1 else "tie of " + " and ".join(near)
            ok = "" if a["auto"] in near else " (**the slower**)"
            L.append(f"| {a['vertices']:,} | {a['precision']} | "
                     + " | ".join(fmt(t[sc]) if sc in t else "-" for sc in scheds)
                     + f" | {a['fastest']} | {a['auto']}{ok} |")
    # targets
    L.append("")
    L.append("Targets of the performance issue (7 relaxations, f32; the CPU ones on these "
             "2 cores, the CPU backend):")
    L.append("")
    for t in R["targets"]:
        if t["met"] is None:
            L.append(f"- {t['what']}: **not measured** ({t['measured']}).")
            continue
        L.append(f"- {t['what']}: measured {t['measured']}; **{'met' if t['met'] else 'not met'}**"
                 + (f" ({t['note']})" if t.get("note") else "") + ".")
    # sweep
    if R["sweeps"]:
        L.append("")
        size = R["args"]["sweep_size"]
        L.append(f"Relaxation sweep at {R['meshes'][str(size)]['vertices']:,} vertices "
                 "(muscle = tendon = k, so k Jacobi sweeps a step): steps/s (median), and "
                 "ns per edge-iteration")
        L.append("")
        ks = [s["sweeps"] for s in R["sweeps"][0]["sweep"]]
        L.append("| backend | prec | schedule | " + " | ".join(f"k={k}" for k in ks) + " |")
        L.append("| --- | --- | --- | " + " | ".join(["---"] * len(ks)) + " |")
        e = R["meshes"][str(size)]["edges"]
        for r in R["sweeps"]:
            lab = next((b["label"] for b in R["backends"] if b["arch"] == r["arch"]), r["arch"])
            cells = [f"{fmt(1 / s['timing']['median'])} ({fmt(s['timing']['median'] / (e * (s['sweeps'] + 1)) * 1e9)} ns)"
                     for s in r["sweep"]]
            L.append(f"| {lab} | {r['precision']} | {r['schedule']} | " + " | ".join(cells) + " |")
        if len(R["sweeps"][0]["sweep"]) >= 2:
            s0 = R["sweeps"][0]["sweep"]
            a, b = s0[0], s0[-1]
            per = (b["timing"]["median"] - a["timing"]["median"]) / (b["sweeps"] - a["sweeps"])
            L.append("")
            L.append(f"On {R['sweeps'][0]['arch']} {R['sweeps'][0]['precision']} "
                     f"{R['sweeps'][0]['schedule']} each extra sweep costs "
                     f"{per * 1e3:.3g} ms ({per / e * 1e9:.3g} ns per edge); a step with no "
                     f"relaxation costs {a['timing']['median'] * 1e3:.3g} ms.")
    # profile
    if R["profiles"]:
        L.append("")
        L.append("Where a step's time goes (CPU backend, f32): each solver kernel wrapped to end "
                 "with `ti.sync()` while `Simulation.step` runs; ms per step (launches per step). "
                 "\"Python and the rest\" is the step minus its kernels: control, the "
                 "health check every 10 steps, launch overhead. A count of 0.1 is once every "
                 "10 steps: the serial and split schedules' `advance_steps` runs 10 steps a "
                 "launch.")
        L.append("")
        sizes = [p["size"] for p in R["profiles"]]
        names = []
        for p in R["profiles"]:
            names += [k for k in p["profile"]["kernels"] if k not in names]
        L.append("| part | " + " | ".join(f"{R['meshes'][str(p['size'])]['vertices']:,} v, {p['schedule']}"
                                         for p in R["profiles"]) + " |")
        L.append("| --- | " + " | ".join(["---"] * len(sizes)) + " |")
        for nm in names:
            cells = []
            for p in R["profiles"]:
                k = p["profile"]["kernels"].get(nm)
                cells.append(f"{k['s_per_step'] * 1e3:.3g} ({k['calls_per_step']:.3g})" if k else "-")
            L.append(f"| `{nm}` | " + " | ".join(cells) + " |")
        L.append("| Python and the rest | " + " | ".join(
            f"{p['profile']['python_and_rest_s'] * 1e3:.3g}" for p in R["profiles"]) + " |")
        L.append("| step, profiled | " + " | ".join(
            f"{p['profile']['step_s'] * 1e3:.3g}" for p in R["profiles"]) + " |")
        L.append("| step, unprofiled median | " + " | ".join(
            f"{p['timing']['median'] * 1e3:.3g}" for p in R["profiles"]) + " |")
        L.append("| empty kernel launch + sync | " + " | ".join(
            f"{p['profile']['empty_kernel_launch_s'] * 1e3:.3g}" for p in R["profiles"]) + " |")

    # agreement
    if R["agreement"]:
        a = R["agreement"]
        L.append("")
        L.append(f"Agreement after {a['steps']} steps from rest at {a['vertices']:,} vertices "
                 f"(dt {a['dt']:g} s): max abs difference of positions from {a['reference']}, mm "
                 f"(largest displacement from rest {a['max_displacement_mm']:.3g} mm):")
        L.append("")
        for k, v in a["max_abs_diff_mm"].items():
            L.append(f"- {k}: {v:.3g}")
    L.append("")
    bwl = ", ".join(f"{k.replace('_gbs', '')} {v}" for k, v in bw.items() if k.endswith("_gbs")
                    and k not in ("dram_gbs", "cache_gbs"))
    L.append(f"Bandwidth (GB/s): {bwl}.")
    return "\n".join(L)


def device_bandwidth_note(backends: list[dict]) -> str:
    """How the floor of the other backends' rows comes about, with their bandwidths."""
    bws = [f"{b['label']} {b['bandwidth_gbs']:g} GB/s ({b['bandwidth_field_mib']} MiB)"
           for b in backends if b["available"] and b.get("bandwidth_gbs")]
    if not bws:
        return ""
    return (" The rows of the other backends take that backend's own memory instead, a "
            "kernel copying an f32 field into another (read and write counted, best of 7; "
            "the field's size in brackets): " + ", ".join(bws) + "; they have no cache figure.")


def docs_section(R: dict) -> str:
    """The docs section a run's table belongs in: the GPU one if the machine has a GPU
    (``nvidia-smi`` lists one) or a GPU backend started, so that a GPU machine's run, even
    one whose GPU backends all failed, leaves the 2-core CPU table alone."""
    gpu = R["machine"].get("gpus") or any(is_hardware_gpu(b) for b in R["backends"])
    return SECTION_GPU if gpu else SECTION


def docs_command(R: dict) -> str:
    """The command(s) that give a run's docs section."""
    if docs_section(R) == SECTION_GPU:
        return ("bash scripts/device_bench.sh   # on the GPU machine; then, here:\n"
                "python scripts/bench.py --from-json FILES_AT/bench_gpu.json --update-docs")
    return f"python scripts/bench.py {R['argv']}"


def update_docs(text: str, path: Path, section: str = SECTION,
                command: str = "python scripts/bench.py --update-docs") -> None:
    doc = path.read_text()
    body = section + "\n\n```sh\n" + command + "\n```\n\n" + text.strip() + "\n"
    pat = re.compile(r"^" + re.escape(section) + r".*?(?=^## |\Z)", re.S | re.M)
    if pat.search(doc):
        doc = pat.sub(lambda _: body + "\n", doc, count=1).rstrip() + "\n"
    else:
        doc = doc.rstrip() + "\n\n" + body
    path.write_text(doc)


# ================================================================ threads by size
def thread_label(t) -> str:
    return f"{t} thread{'s' if str(t) != '1' else ''}"


THREADS_TIE = 0.05  #: a median paired speed-up within 1 +- this is a tie (the machine's noise)


def thread_verdict(R: dict) -> dict:
    """Per size: the speed-up of the most threads over the fewest, paired within each round
    (same moment, so load from other work cancels), its median, and which one wins
    (a tie within :data:`THREADS_TIE`)."""
    threads = R["args"]["threads"]
    lo, hi = threads[0], threads[-1]
    out = {}
    for n in R["meshes"]:
        pairs = {}
        for r in R.get("runs", []):
            if str(r["size"]) == n and "timing" in r:
                pairs.setdefault(r["round"], {})[r["threads"]] = r["timing"]["median"]
        ratios = [p[lo] / p[hi] for _, p in sorted(pairs.items()) if lo in p and hi in p]
        med = float(np.median(ratios)) if ratios else None
        win = (None if med is None else hi if med > 1 + THREADS_TIE
               else lo if med < 1 - THREADS_TIE else "tie")
        out[n] = {"vertices": R["meshes"][n]["vertices"], "speedups": ratios,
                  "median_speedup": med, "faster": win}
    return out


def provenance(mach: dict, script: str, argv: str) -> str:
    """The machine, the software and the command and commit that measured a table."""
    git = mach.get("git", {})
    dirty = (f" with uncommitted changes to {', '.join(git['modified'])}"
             if git.get("modified") else "")
    gpus = "".join(f", GPU {g}" for g in mach.get("gpus", []))
    return (f"Machine: {mach['cpu']}, {mach['logical_cpus']} logical CPUs, {mach['mem_gib']} "
            f"GiB{gpus}, {mach['os']}; Taichi {mach['taichi']}, NumPy {mach['numpy']}, Python "
            f"{mach['python']}. Measured {mach['date']} by `python {script}"
            f"{' ' + argv if argv else ''}`, on commit {git.get('head', '?')}{dirty}.")


def markdown_threads(R: dict) -> str:
    """Steps/s per mesh size and CPU thread count, the ratio and the crossover."""
    mach = R["machine"]
    threads = R["args"]["threads"]
    L = [provenance(mach, "scripts/bench.py", R["argv"]), "",
         "Setup as in the physics-steps table (procedural mesh, `quiet_breathing`, 2 muscle + 5 "
         "tendon relaxations, `Simulation.step(n)` in blocks ended by `ti.sync()`, compilation "
         "excluded, median of the repeats with the min-max spread), each row and thread count in "
         "its own process, started with `init_backend(..., threads=N)` "
         "(`ti.init(cpu_max_num_threads=N)`). "
         f"The thread counts alternate within each of {R['args']['rounds']} rounds, so that "
         "load from other work on the machine falls on both alike; the steps/s shown are the "
         "best median of the rounds, and the speed-up is paired within each round (its median "
         f"in bold; within +-{THREADS_TIE:.0%} counts as a tie).", ""]
    numeric = list(threads)
    head = "| vertices | edges | " + " | ".join(f"{thread_label(t)} steps/s (spread)" for t in threads)
    if len(numeric) >= 2:
        head += f" | speed-up of {numeric[-1]} threads over {numeric[0]}, per round | faster"
    L.append(head + " |")
    L.append("| --- | --- | " + " | ".join(["---"] * (len(threads) + 2 * (len(numeric) >= 2))) + " |")
    verdict = thread_verdict(R) if len(numeric) >= 2 else {}
    for n, row in R["by_size"].items():
        m = R["meshes"][n]
        cells = []
        for t in threads:
            r = row.get(str(t))
            if not r or "timing" not in r:
                cells.append((r or {}).get("error", "-")[:60])
                continue
            tm = r["timing"]
            cells.append(f"{fmt(1 / tm['median'])} ({fmt(1 / tm['max'])}-{fmt(1 / tm['min'])})")
        line = f"| {m['vertices']:,} | {m['edges']:,} | " + " | ".join(cells)
        if len(numeric) >= 2:
            v = verdict[n]
            sp = ", ".join(f"{x:.2f}" for x in v["speedups"])
            med = "-" if v["median_speedup"] is None else f"**{v['median_speedup']:.2f}x**"
            win = {None: "-", "tie": "tie"}.get(v["faster"], thread_label(v["faster"]))
            line += f" | {sp} ({med}) | {win}"
        L.append(line + " |")
    if R.get("crossover"):
        L.append("")
        L.append(R["crossover"])
    return "\n".join(L)


def main_threads(args, sizes, log) -> int:
    """Steps/s by mesh size and CPU thread count (no bandwidth, NumPy, sweep or profile)."""
    T0 = time.perf_counter()
    threads = sorted(set(args.threads))
    if threads[0] < 1:
        log("--threads takes positive integers")
        return 2
    args.threads = threads
    R = {"machine": machine(), "argv": " ".join(sys.argv[1:]), "args": {
        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "worker"}}
    arch = "cpu"
    prec = args.precisions[0]
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        log("meshes ...")
        R["meshes"] = {str(n): prepare_mesh(n, args.link_max, tmp, log) for n in sizes}
        R["by_size"] = {str(n): {} for n in sizes}
        for rnd in range(args.rounds):
            for n in sizes:
                m = R["meshes"][str(n)]
                base = {"size": n, "model_path": m["model_path"], "dt": m["dt"],
                        "stability": m["stability"], "repeats": args.repeats,
                        "block_s": args.block_s, "arch": arch, "precision": prec,
                        "schedule": "parallel"}  # threads mean nothing to a serial loop
                # alternate the order of the thread counts between rounds
                for t in (threads if rnd % 2 == 0 else threads[::-1]):
                    r = run_worker(dict(base, threads=t), tmp, args.worker_timeout)
                    r["round"] = rnd
                    R.setdefault("runs", []).append(r)
                    best = R["by_size"][str(n)].get(str(t))
                    if "timing" in r and (best is None or "timing" not in best
                                          or r["timing"]["median"] < best["timing"]["median"]):
                        R["by_size"][str(n)][str(t)] = r
                    elif best is None:
                        R["by_size"][str(n)][str(t)] = r
                    if "timing" in r:
                        log(f"  round {rnd} {m['vertices']:>8,} {thread_label(t):>16}: "
                            f"{1 / r['timing']['median']:9.1f} steps/s "
                            f"({1 / r['timing']['max']:.1f}-{1 / r['timing']['min']:.1f}), "
                            f"{r['threads_in_use']} threads  [total {time.perf_counter() - T0:.0f} s]")
                    else:
                        log(f"  round {rnd} {m['vertices']:>8,} {thread_label(t)}: {r['error']}")
        for m in R["meshes"].values():
            m.pop("model_path")
    # crossover between the fewest and the most threads, from the paired speed-ups
    if len(threads) >= 2:
        lo, hi = threads[0], threads[-1]
        v = sorted(thread_verdict(R).values(), key=lambda d: d["vertices"])
        R["thread_verdict"] = v
        wins_lo = [d["vertices"] for d in v if d["faster"] == lo]
        wins_hi = [d["vertices"] for d in v if d["faster"] == hi]
        ties = [d["vertices"] for d in v if d["faster"] == "tie"]
        parts = []
        if wins_lo:
            parts.append(f"{thread_label(lo)} faster at " + ", ".join(f"{x:,}" for x in wins_lo))
        if wins_hi:
            parts.append(f"{thread_label(hi)} faster at " + ", ".join(f"{x:,}" for x in wins_hi))
        if ties:
            parts.append("a tie at " + ", ".join(f"{x:,}" for x in ties))
        R["crossover"] = ("By the median paired speed-up: " + "; ".join(parts) + " vertices."
                          + ("" if wins_lo else f" {thread_label(lo)} is faster at no size "
                             "measured."))
    R["total_s"] = round(time.perf_counter() - T0, 1)
    json_path = args.json if args.json != ROOT / "out" / "bench.json" else ROOT / "out" / "bench_threads.json"
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(R, indent=1))
    md = markdown_threads(R)
    print(md)
    if args.update_docs:
        update_docs(md, args.docs, SECTION_THREADS, f"python scripts/bench.py {R['argv']}")
        log(f"updated {args.docs}")
    log(f"wrote {json_path} in {R['total_s']} s")
    return 0


# =========================================================================== main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--probe", help=argparse.SUPPRESS)
    ap.add_argument("--sizes", type=int, nargs="+", help=f"vertex counts (default {SIZES})")
    ap.add_argument("--quick", action="store_true", help=f"sizes {QUICK_SIZES}, 3 repeats")
    ap.add_argument("--backends", "--arch", nargs="+", default=ARCHES, dest="backends",
                    help="arches to try (e.g. --arch cuda, --arch vulkan cpu)")
    ap.add_argument("--precisions", nargs="+", default=["f32", "f64"])
    ap.add_argument("--schedules", nargs="+", default=["serial", "split", "parallel"],
                    choices=["serial", "split", "parallel"],
                    help="schedules of the step on the cpu backend (other backends: parallel)")
    ap.add_argument("--repeats", type=int, default=5, help="timed blocks per run (3 above 200k)")
    ap.add_argument("--block-s", type=float, default=0.3, help="target seconds per timed block")
    ap.add_argument("--sweep", type=int, nargs="*", default=[0, 2, 5, 10, 20],
                    help="relaxation counts (muscle = tendon) for the sweep; empty: none")
    ap.add_argument("--sweep-size", type=int, default=7000, help="mesh size of the sweep")
    ap.add_argument("--check-size", type=int, default=7000, help="mesh size of the agreement check")
    ap.add_argument("--check-steps", type=int, default=200, help="0: no agreement check")
    ap.add_argument("--profile-sizes", type=int, nargs="*", default=[7000, 60000, 1000000])
    ap.add_argument("--numpy-max", type=int, default=60000, help="largest size for the NumPy baseline")
    ap.add_argument("--link-max", type=int, default=60000, help="largest size generated with links")
    ap.add_argument("--duel-rounds", type=int, default=10,
                    help="alternating rounds of the schedules against each other, one process "
                    "per size and precision (0: compare the per-row runs)")
    ap.add_argument("--worker-timeout", type=float, default=240, help="time box per process (s)")
    ap.add_argument("--deadline-s", type=float, default=0,
                    help="start no more measurements after this many seconds, so that the "
                    "JSON is written within a time box (0: none)")
    ap.add_argument("--threads", nargs="+", type=int, metavar="N",
                    help="compare CPU thread counts (ti.init cpu_max_num_threads) by mesh size "
                    "instead; only the cpu backend and the first precision; no bandwidth, "
                    "NumPy, sweep or profile; writes out/bench_threads.json and its own docs "
                    "section")
    ap.add_argument("--rounds", type=int, default=2,
                    help="with --threads: interleaved rounds over the thread counts (best kept)")
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "bench.json")
    ap.add_argument("--from-json", type=Path, metavar="JSON",
                    help="measure nothing: write the markdown (and with --update-docs the "
                    "docs section) again from the JSON of an earlier run")
    ap.add_argument("--update-docs", action="store_true")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "benchmarks.md")
    args = ap.parse_args()
    if args.worker:
        return worker_main(args.worker)
    if args.probe:
        return probe_main(args.probe)
    sizes = args.sizes or (QUICK_SIZES if args.quick else SIZES)
    if args.quick:
        args.repeats = min(args.repeats, 3)
    sizes = sorted(set(sizes))
    near = lambda n: min(sizes, key=lambda s: abs(math.log(s / n)))  # noqa: E731
    args.sweep_size, args.check_size = near(args.sweep_size), near(args.check_size)
    profile_sizes = sorted({near(n) for n in args.profile_sizes})
    T0 = time.perf_counter()
    log = lambda *a: print(*a, file=sys.stderr, flush=True)  # noqa: E731
    if args.threads:
        return main_threads(args, sizes, log)
    if args.from_json:
        R = json.loads(args.from_json.read_text())
        if args.update_docs and not any("timing" in r for r in R.get("runs", [])):
            log(f"bench.py: {args.from_json} has no measured row: {args.docs} left as it is")
            return 2
        md = markdown(R)
        print(md)
        if args.update_docs:
            update_docs(md, args.docs, docs_section(R), docs_command(R))
            log(f"updated {args.docs}")
        return 0

    R = {"machine": machine(), "argv": " ".join(sys.argv[1:]), "args": {
        k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "worker"},
         "ns_formula": NS_FORMULA}
    R["traffic_model"] = {sc: {p: bytes_per_step(1, 0, 0, 4 if p == "f32" else 8, schedule=sc)
                               for p in ("f32", "f64")} for sc in ("parallel", "serial", "split")}
    for per in R["traffic_model"].values():
        for p in per.values():
            p.pop("bytes_per_step")

    log("backends ...")
    R["backends"] = [probe_backend(a) for a in args.backends]
    for b in R["backends"]:
        log(f"  {b['arch']}: {b.get('label') if b['available'] else b['why']}")
    avail = [b["arch"] for b in R["backends"] if b["available"]]
    if not avail:
        log("bench.py: none of the backends asked for started (" + "; ".join(
            f"{b['arch']}: {b['why']}" for b in R["backends"]) + "): nothing to measure, "
            "nothing written; ask for one that starts here, e.g. --arch cpu")
        return 2
    log("bandwidth ...")
    R["bandwidth"] = measure_bandwidth()
    log(f"  {R['bandwidth']}")

    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        log("meshes ...")
        R["meshes"] = {str(n): prepare_mesh(n, args.link_max, tmp, log) for n in sizes}
        runs, numpy_runs, sweeps, profiles, positions, duels = [], {}, [], [], {}, []
        for n in sizes:
            m = R["meshes"][str(n)]
            reps = args.repeats if m["vertices"] < 200_000 else min(args.repeats, 3)
            base = {"size": n, "model_path": m["model_path"], "dt": m["dt"],
                    "stability": m["stability"], "repeats": reps, "block_s": args.block_s}
            for arch, prec, sched in [(a, p, sc) for a in avail for p in args.precisions
                                      for sc in (args.schedules if a == "cpu" else ["parallel"])]:
                    spec = dict(base, arch=arch, precision=prec, schedule=sched)
                    if n == args.check_size and args.check_steps:
                        spec["check_steps"] = args.check_steps
                        spec["positions_out"] = str(tmp / f"pos_{arch}_{prec}_{sched}.npy")
                    if n == args.sweep_size and args.sweep:
                        spec["sweep"] = args.sweep
                    if arch == "cpu" and prec == "f32" and n in profile_sizes:
                        spec["profile"] = True
                    r = run_worker_in_time(spec, tmp, args, T0)
                    r["schedule"] = sched
                    if "error" not in r:
                        sw = r["relaxations"]["sweeps"]
                        r["ns_per_edge_iteration"] = r["timing"]["median"] / (m["edges"] * (sw + 1)) * 1e9
                        fb = 4 if prec == "f32" else 8
                        through = r.get("through_thickness", False)
                        bps = bytes_per_step(m["vertices"], m["edges"], sw, fb,
                                             m["n_links"] if through else 0,
                                             m.get("n_columns", 0) if through else 0,
                                             sched)["bytes_per_step"]
                        r["bytes_per_step_estimate"] = bps
                        r["working_set_bytes"] = sum(r["field_bytes"].values())
                        dev_bw = next((b.get("bandwidth_gbs") for b in R["backends"]
                                       if b["arch"] == arch and arch != "cpu"), None)
                        if dev_bw:  # the backend's own memory, not the host's
                            r["floor_dram_steps_per_s"] = dev_bw * 1e9 / bps
                            r["floor_cache_steps_per_s"] = None
                        else:
                            r["floor_dram_steps_per_s"] = R["bandwidth"]["dram_gbs"] * 1e9 / bps
                            r["floor_cache_steps_per_s"] = R["bandwidth"]["cache_gbs"] * 1e9 / bps
                        if "positions_out" in spec:
                            positions[f"{arch} {prec} {sched}"] = np.load(spec["positions_out"])
                        if "sweep" in r:
                            sweeps.append({"arch": arch, "precision": prec, "schedule": sched,
                                           "sweep": r.pop("sweep")})
                        if "profile" in r:
                            profiles.append({"size": n, "schedule": sched,
                                             "profile": r["profile"], "timing": r["timing"]})
                        t = r["timing"]
                        log(f"  {m['vertices']:>8,} {arch:>6} {prec} {sched:>8}: "
                            f"{1 / t['median']:9.1f} steps/s "
                            f"({1 / t['max']:.1f}-{1 / t['min']:.1f}), "
                            f"{r['ns_per_edge_iteration']:.2f} ns/edge-iter, "
                            f"{r['field_bytes_per_vertex']:.0f} B/vertex, peak RSS "
                            f"{r['mem']['peak_rss']:.0f} MiB  [{r['wall_s']} s, total "
                            f"{time.perf_counter() - T0:.0f} s]")
                    else:
                        log(f"  {m['vertices']:>8,} {arch:>6} {prec} {sched:>8}: {r['error']}")
                    runs.append(r)
            cpu_schedules = list(args.schedules) if "cpu" in avail else []
            if len(cpu_schedules) >= 2 and args.duel_rounds > 0:
                for prec in args.precisions:
                    spec = dict(base, arch="cpu", precision=prec, duel=cpu_schedules,
                                duel_rounds=args.duel_rounds, duel_block_s=args.block_s / 2)
                    r = run_worker_in_time(spec, tmp, args, T0)
                    duels.append(r)
                    if "error" in r:
                        log(f"  {m['vertices']:>8,}    cpu {prec}    duel: {r['error']}")
                    else:
                        log(f"  {m['vertices']:>8,}    cpu {prec}    duel: " + ", ".join(
                            f"{sc} {1 / t['median']:.4g}" for sc, t in r["duel"].items())
                            + " steps/s")
            if m["vertices"] <= args.numpy_max:
                spec = dict(base, arch="numpy", precision="f64")
                if n == args.check_size and args.check_steps:
                    spec["check_steps"] = args.check_steps
                    spec["positions_out"] = str(tmp / "pos_numpy.npy")
                r = run_worker_in_time(spec, tmp, args, T0)
                numpy_runs[str(n)] = r
                if "error" not in r:
                    if "positions_out" in spec:
                        positions["numpy f64 (reference.py)"] = np.load(spec["positions_out"])
                    log(f"  {m['vertices']:>8,}  numpy f64: {1 / r['timing']['median']:9.1f} steps/s")
                else:
                    log(f"  {m['vertices']:>8,}  numpy f64: {r['error']}")
        R["runs"], R["numpy"], R["sweeps"], R["profiles"] = runs, numpy_runs, sweeps, profiles
        for m in R["meshes"].values():
            m.pop("model_path")

        # agreement of positions
        R["agreement"] = None
        ref_key = next((k for pre in ("cpu f64", "numpy f64") for k in positions
                        if k.startswith(pre)), next(iter(positions), None))
        if ref_key:
            ref = positions[ref_key]
            mc = R["meshes"][str(args.check_size)]
            rest = np.load(tmp / f"model_{args.check_size}.npz")["rest_positions"]
            R["agreement"] = {
                "steps": args.check_steps, "vertices": mc["vertices"], "dt": mc["dt"],
                "reference": ref_key, "max_displacement_mm": float(np.abs(ref - rest).max()),
                "max_abs_diff_mm": {k: float(np.abs(v.astype(np.float64) - ref).max())
                                    for k, v in positions.items() if k != ref_key}}

    # targets
    from taichi_diaphragm.config import Params
    from taichi_diaphragm.sim import pick_schedule

    def auto_schedule(m):
        return pick_schedule(Params().solver, m["vertices"], "x64")

    def sps(size_pred, arch="cpu", prec="f32"):
        """The run that solver.schedule: auto would make (or the only schedule measured)."""
        for r in sorted(runs, key=lambda r: r["schedule"] != auto_schedule(
                R["meshes"][str(r["size"])])):
            if (r["arch"], r["precision"]) == (arch, prec) and size_pred(R["meshes"][str(r["size"])]) \
                    and "timing" in r:
                return r, 1 / r["timing"]["median"], R["meshes"][str(r["size"])]
        return None, None, None

    # which schedule auto picks at each size, against which was faster in the duel
    # (the per-row runs where there was none)
    R["auto"], R["duel_rounds"] = [], args.duel_rounds
    for n in sizes:
        m = R["meshes"][str(n)]
        for prec in args.precisions:
            d = next((r["duel"] for r in duels if (r["precision"], r["size"]) == (prec, n)
                      and "duel" in r), None)
            t = ({sc: 1 / v["median"] for sc, v in d.items()} if d else
                 {r["schedule"]: 1 / r["timing"]["median"] for r in runs
                  if (r["arch"], r["precision"], r["size"]) == ("cpu", prec, n) and "timing" in r})
            if len(t) >= 2:
                R["auto"].append({"vertices": m["vertices"], "precision": prec,
                                  "steps_per_s": t, "auto": auto_schedule(m),
                                  "source": "duel" if d else "rows"})

    tg = []
    r7, s7, m7 = sps(lambda m: 5000 <= m["vertices"] <= 9000)
    if r7:
        tg.append({"what": f"{TARGET_STEPS_7K:,.0f} steps/s at about 7k vertices", "met": s7 >= TARGET_STEPS_7K,
                   "measured": f"{s7:,.0f} steps/s at {m7['vertices']:,} vertices "
                               f"({r7['schedule']} schedule, as auto picks)"})
    r1, s1, m1 = sps(lambda m: m["vertices"] >= 700_000)
    if r1:
        tg.append({"what": f"{TARGET_STEPS_1M:g} steps/s at 1M vertices", "met": s1 >= TARGET_STEPS_1M,
                   "measured": f"{s1:.3g} steps/s at {m1['vertices']:,} vertices "
                               f"({r1['schedule']} schedule, as auto picks)",
                   "note": None if m1["linked"] else "mesh without sheet links, about a third fewer edges "
                   "than a linked one"})
    bpv = [(R["meshes"][str(r["size"])], r["field_bytes_per_vertex"]) for r in runs
           if (r["arch"], r["precision"]) == ("cpu", "f32") and "field_bytes_per_vertex" in r
           and r["schedule"] == auto_schedule(R["meshes"][str(r["size"])])]
    if bpv:
        worst = max(bpv, key=lambda t: t[1])
        tg.append({"what": f"at most about {TARGET_BYTES_PER_VERTEX:.0f} bytes of device memory per vertex",
                   "met": worst[1] <= TARGET_BYTES_PER_VERTEX * 1.05,
                   "measured": ", ".join(f"{b:.0f} B at {m['vertices']:,}{'' if m['linked'] else ' (unlinked)'}"
                                         for m, b in bpv) + " (solver and through-thickness fields, "
                               "f32, the schedule auto picks)"})
    gpus = [b for b in R["backends"] if is_hardware_gpu(b)]
    g1 = [(1 / r["timing"]["median"], r, R["meshes"][str(r["size"])]) for r in runs
          if any(b["arch"] == r["arch"] for b in gpus) and r["precision"] == "f32"
          and "timing" in r and R["meshes"][str(r["size"])]["vertices"] >= 700_000]
    what = f"{TARGET_STEPS_GPU_1M:,.0f} steps/s at 1M vertices on a GPU"
    if g1:
        s, r, m = max(g1, key=lambda t: t[0])
        lab = next(b["label"] for b in gpus if b["arch"] == r["arch"])
        tg.append({"what": what, "met": s >= TARGET_STEPS_GPU_1M,
                   "measured": f"{fmt(s)} steps/s at {m['vertices']:,} vertices on {lab}"})
    else:
        tried = [b for b in R["backends"] if b["arch"] != "cpu"]
        why = ("no f32 run at 1M vertices on the GPU" if gpus else
               "no GPU backend was tried (--arch)" if not tried else
               "no GPU backend started here: " + "; ".join(
                   f"{b['arch']} {b['why']}" if not b["available"] else
                   f"{b['arch']} ran on a CPU rasteriser ({b.get('device', '?')})"
                   for b in tried))
        tg.append({"what": what, "met": None, "measured": why})
    R["targets"] = tg
    R["total_s"] = round(time.perf_counter() - T0, 1)

    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(R, indent=1))
    md = markdown(R)
    print(md)
    if args.update_docs:
        update_docs(md, args.docs, docs_section(R), docs_command(R))
        log(f"updated {args.docs}")
    log(f"wrote {args.json} in {R['total_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
