#!/usr/bin/env python
"""Constraint residual per CDM iteration: Jacobi against graph-coloured Gauss-Seidel.

On the procedural mesh under a preset (``quiet_breathing`` by default), a Simulation runs
to mid-inspiration of its second breath; one more step's integration pass (forces and
Verlet, no relaxation) gives the prediction ``x_pred`` that the CDM relaxes. From that same
prediction, every variant runs 0..N iterations with every tissue active, and after each
one the residual |L - L0| / L0 over the edges of each tissue is recorded (RMS and max):

- Jacobi (``Solver.relax_distance_constraints``) with the preset's omega and omega = 1;
- coloured Gauss-Seidel (:class:`taichi_diaphragm.gauss_seidel.ColouredGaussSeidel`),
  one launch of one parallel loop per colour, with the same two omegas and omega = 2
  (each vertex's correction w_i / (w_i + w_j) assumes both ends move; in Gauss-Seidel the
  neighbours stand still while i moves, so omega = 2 is the exact local projection);
- (all with ``solver.constraints: cdm``, the thesis's rigid constraints, whatever the
  preset says: that is what the Gauss-Seidel class relaxes);
- the thesis's schedule, 2 muscle + 5 tendon Jacobi iterations (muscle edges relaxed in
  the first 2 only), and the Gauss-Seidel schedules (m muscle, t tendon) for m, t <= 6,
  to find the cheapest one whose residual per tissue is no larger (within 0.5%).

It also times one iteration of each (``ti.sync()`` around a block, compilation excluded).

From a state that earlier steps have already relaxed, a few more iterations change the
residual very little, so the single prediction hardly tells the schedules apart. The
script therefore also runs the whole simulation from rest to the same instant with each
schedule (Gauss-Seidel swapped in for the Jacobi loop of ``Simulation._relax`` here, in
the script only), and compares the state there: the residual per tissue and the
displacement, which is where the relaxation count acts as a stiffness.

    python scripts/residuals.py                   # writes out/residuals.json and .png
    python scripts/residuals.py --update-docs     # and the section in docs/benchmarks.md

A benchmark, not a test: nothing here asserts a speed or a residual.
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

SECTION = "## Constraint residual per iteration: Jacobi vs coloured Gauss-Seidel"
TISSUES = ("muscle", "tendon")
GROUPS = TISSUES + ("all",)
SCHEDULE_MAX = 6
#: (solver, muscle, tendon, omega; None = the preset's) run from rest to the same instant
STEADY_RUNS = [("jacobi", 2, 5, None), ("jacobi", 1, 3, None), ("gs", 2, 5, None),
               ("gs", 1, 3, None), ("gs", 1, 2, None), ("gs", 2, 5, 1.0), ("gs", 2, 5, 2.0),
               ("gs", 1, 3, 2.0)]
MATCH_TOL = 0.005  #: a residual within 0.5% above the target counts as a match


def residuals(x: np.ndarray, edges: np.ndarray, rest: np.ndarray, tissue: np.ndarray) -> dict:
    """RMS and max of |L - L0| / L0 over the edges of each tissue (0 muscle, 1 tendon) and
    over all edges."""
    x = x.astype(np.float64)
    strain = np.abs(np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1) - rest) / rest
    out = {}
    for name in GROUPS:
        s = strain if name == "all" else strain[tissue == TISSUES.index(name)]
        out[name] = {"rms": float(np.sqrt(np.mean(s * s))) if len(s) else 0.0,
                     "max": float(s.max()) if len(s) else 0.0}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=7000, help="procedural mesh vertices")
    ap.add_argument("--preset", default="quiet_breathing")
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--breath-fraction", type=float, default=0.5,
                    help="where in the second breath's inspiration to take the prediction "
                    "(0 start, 1 peak; default mid-inspiration)")
    ap.add_argument("--time-iterations", type=int, default=200,
                    help="iterations per timed block")
    ap.add_argument("--threads", type=int, help="CPU threads (default: every core)")
    ap.add_argument("--json", type=Path, default=ROOT / "out" / "residuals.json")
    ap.add_argument("--png", type=Path, default=ROOT / "out" / "residuals.png")
    ap.add_argument("--update-docs", action="store_true")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "benchmarks.md")
    args = ap.parse_args()
    T0 = time.perf_counter()
    log = lambda *a: print(*a, file=sys.stderr, flush=True)  # noqa: E731

    from bench import machine, update_docs

    from taichi_diaphragm.backend import current_threads, init_backend
    from taichi_diaphragm.coloring import colour_model
    from taichi_diaphragm.config import load_preset
    from taichi_diaphragm.drivers import peak_phase
    from taichi_diaphragm.fields import point_field, points_from_numpy, points_to_numpy
    from taichi_diaphragm.mesh.procedural import generate_diaphragm
    from taichi_diaphragm.model import build_model
    from taichi_diaphragm.stability import time_step_report

    init_backend("cpu", "f32", quiet=True, threads=args.threads)
    import taichi as ti

    from taichi_diaphragm.gauss_seidel import ColouredGaussSeidel
    from taichi_diaphragm.sim import Simulation

    mesh = generate_diaphragm(args.size)
    model = build_model(mesh)
    params = load_preset(args.preset)
    # both solvers here relax the thesis's rigid distance constraints (the CDM), which is
    # what ColouredGaussSeidel implements; the preset may default to XPBD constraints
    if hasattr(params.solver, "constraints"):
        params.solver.constraints = "cdm"
    # the prediction is read from the parallel schedule's x_pred (the serial one relaxes
    # it in place), and ColouredGaussSeidel runs on that solver
    params.solver.schedule = "parallel"
    params.solver.dt = time_step_report(model, params).stable_dt()
    dt = params.solver.dt
    b = params.breathing
    omega = params.solver.relaxation_factor
    n_m, n_t = params.tissues.muscle.relaxations, params.tissues.tendon.relaxations
    sim = Simulation(model, params, arch="cpu", warn=lambda *_: None)
    s = sim.solver
    target = b.period * (1.0 + args.breath_fraction * peak_phase(b.waveform, b.ie_ratio))
    n_steps = max(1, int(round(target / dt)) - 1)
    sim.step(n_steps)
    # one more step's integration pass only: the prediction the CDM would relax
    relax = sim._relax
    sim._relax = lambda *a, **k: None
    try:
        sim.step(1)
    finally:
        sim._relax = relax
    ti.sync()
    x_pred = points_to_numpy(s.x_pred)
    phase, drive = sim.phase, sim.control.drive
    log(f"prediction at step {sim.step_count}, t = {sim.time:.3f} s, phase {phase:.3f}, "
        f"drive {drive:.2f} ({time.perf_counter() - T0:.1f} s)")

    edges, rest = model.edges, model.rest_length
    tissue = model.edge_tissue.astype(int)
    res = lambda f: residuals(points_to_numpy(f), edges, rest, tissue)  # noqa: E731
    a = point_field(float, shape=model.n_vertices)
    bb = point_field(float, shape=model.n_vertices)
    t_col = time.perf_counter()
    colouring = colour_model(model)
    colour_s = time.perf_counter() - t_col
    gs = ColouredGaussSeidel(s, colouring)
    log(f"{colouring.n_colours} colours (sizes {colouring.sizes().tolist()}) in {colour_s:.2f} s")
    kinematic = ~model.free

    def jacobi(n_muscle, n_tendon, w, record=True):
        points_from_numpy(a, x_pred)
        src, dst = a, bb
        curve = [res(src)] if record else []
        for k in range(max(n_muscle, n_tendon)):
            s.relax_distance_constraints(src, dst, int(k < n_muscle), int(k < n_tendon), w, 0, dt)
            src, dst = dst, src
            if record:
                curve.append(res(src))
        return curve, src

    def gauss_seidel(n_muscle, n_tendon, w, record=True):
        points_from_numpy(a, x_pred)
        curve = [res(a)] if record else []
        for k in range(max(n_muscle, n_tendon)):
            gs.sweep(a, k < n_muscle, k < n_tendon, w)
            if record:
                curve.append(res(a))
        return curve, a

    N = args.iterations
    omegas = list(dict.fromkeys([omega, 1.0]))
    gs_omegas = list(dict.fromkeys([omega, 1.0, 2.0]))
    curves = {}
    for w in omegas:
        curves[f"jacobi omega={w:g}"] = jacobi(N, N, w)[0]
    for w in gs_omegas:
        c, f = gauss_seidel(N, N, w)
        curves[f"gs omega={w:g}"] = c
        moved = np.abs(points_to_numpy(f)[kinematic] - x_pred[kinematic]).max(initial=0.0)
        assert moved == 0.0 and np.isfinite(points_to_numpy(f)).all()
    thesis = jacobi(n_m, n_t, omega)[0]
    target_res = thesis[-1]
    log(f"Jacobi {n_m}/{n_t} (omega {omega:g}): " + ", ".join(
        f"{t} rms {target_res[t]['rms']:.3g}" for t in TISSUES))

    # cheapest GS schedule (m, t) whose RMS residual per tissue is no larger
    grid = {}
    for w in gs_omegas:
        best = None
        for m in range(SCHEDULE_MAX + 1):
            for t in range(SCHEDULE_MAX + 1):
                r = res(gauss_seidel(m, t, w, record=False)[1])
                grid[f"omega={w:g} m={m} t={t}"] = r
                ok = all(r[k]["rms"] <= target_res[k]["rms"] * (1 + MATCH_TOL) for k in TISSUES)
                key = (max(m, t), m + t)
                if ok and (best is None or key < best[0]):
                    best = (key, m, t, r)
        grid[f"best omega={w:g}"] = None if best is None else {
            "muscle": best[1], "tendon": best[2], "sweeps": best[0][0], "residual": best[3]}
        log(f"GS omega {w:g}: cheapest schedule matching Jacobi {n_m}/{n_t}: "
            + ("none within 6/6" if best is None else f"{best[1]} muscle / {best[2]} tendon"))

    # iterations (everything active) needed to reach the thesis schedule's residual
    def first_at_or_below(curve, t):
        return next((k for k, r in enumerate(curve)
                     if r[t]["rms"] <= target_res[t]["rms"] * (1 + MATCH_TOL)), None)

    match = {name: {t: first_at_or_below(c, t) for t in GROUPS} for name, c in curves.items()}
    # how much of the start's residual each solver removes, GS against Jacobi (same omega)
    gain = {}
    for w in omegas:
        cj, cg = curves[f"jacobi omega={w:g}"], curves[f"gs omega={w:g}"]
        for k in (2, 5, 20):
            if k < len(cj):
                dj = cj[0]["all"]["rms"] - cj[k]["all"]["rms"]
                dg = cg[0]["all"]["rms"] - cg[k]["all"]["rms"]
                gain[f"omega={w:g} k={k}"] = {"jacobi": dj, "gs": dg,
                                              "ratio": dg / dj if dj else None}

    # time per iteration (all tissues on), blocks of the two solvers alternating
    def time_both(fns, n, rounds=7):
        for fn in fns:
            fn(3)
        ti.sync()
        per = [[] for _ in fns]
        for _ in range(rounds):
            for k, fn in enumerate(fns):
                t0 = time.perf_counter()
                fn(n)
                ti.sync()
                per[k].append((time.perf_counter() - t0) / n)
        return [(min(p), float(np.median(p))) for p in per]

    def run_jacobi(n):
        src, dst = a, bb
        for _ in range(n):
            s.relax_distance_constraints(src, dst, 1, 1, omega, 0, dt)
            src, dst = dst, src

    def run_gs(n):
        for _ in range(n):
            gs.sweep(a, True, True, omega)

    # whole runs from rest to the same instant, one per schedule
    rest_x = model.rest_positions
    free = model.free
    steady = []
    for kind, sm, st, sw in STEADY_RUNS:
        w = omega if sw is None else sw
        p2 = copy.deepcopy(params)
        p2.tissues.muscle.relaxations, p2.tissues.tendon.relaxations = sm, st
        p2.solver.relaxation_factor = w
        p2.solver.sweep = "gauss_seidel" if kind == "gs" else "jacobi"
        p2.breathing.instant_change = True
        sim.set_params(p2)
        sim.reset()
        t0 = time.perf_counter()
        try:
            sim.step(n_steps + 1)
            ti.sync()
            ok = True
        except Exception as exc:  # noqa: BLE001  (divergence is a result here)
            ok = str(exc)[:120]
        wall = time.perf_counter() - t0
        x = sim.positions()
        d = x - rest_x
        steady.append({"solver": kind, "muscle": sm, "tendon": st, "omega": w, "ok": ok,
                       "residual": residuals(x, edges, rest, tissue),
                       "mean_caudal_mm": float(-d[free, 2].mean()),
                       "max_displacement_mm": float(np.linalg.norm(d, axis=1).max()),
                       "steps_per_s": (n_steps + 1) / wall})
        log(f"  whole run {kind} {sm}/{st} omega {w:g}: mean caudal "
            f"{steady[-1]['mean_caudal_mm']:.3f} mm, RMS strain all "
            f"{steady[-1]['residual']['all']['rms']:.4f}, {steady[-1]['steps_per_s']:.0f} steps/s")
    sim.set_params(params)

    points_from_numpy(a, x_pred)
    n_time = args.time_iterations
    (jb, jm), (gb, gm) = time_both([run_jacobi, run_gs], n_time)
    timing = {"jacobi_s_per_iteration": jb, "gs_s_per_iteration": gb,
              "jacobi_median_s": jm, "gs_median_s": gm, "rounds": 7,
              "gs_over_jacobi": gb / jb, "gs_over_jacobi_median": gm / jm}

    R = {"machine": machine(), "argv": " ".join(sys.argv[1:]), "threads": current_threads(),
         "mesh": {"requested": args.size, "vertices": model.n_vertices, "edges": model.n_edges,
                  "edges_per_tissue": {t: int((tissue == k).sum()) for k, t in enumerate(TISSUES)}},
         "preset": args.preset, "constraints": getattr(params.solver, "constraints", "cdm"),
         "dt": dt, "omega": omega, "thesis_schedule": [n_m, n_t],
         "prediction": {"step": sim.step_count, "time_s": sim.time, "phase": phase,
                        "drive": drive},
         "colouring": {"n_colours": colouring.n_colours, "sizes": colouring.sizes().tolist(),
                       "seconds": colour_s},
         "curves": curves, "thesis_jacobi_curve": thesis, "gs_schedules": grid,
         "iterations_to_match_thesis": match, "reduction_gs_vs_jacobi": gain,
         "match_tolerance": MATCH_TOL, "timing": timing, "whole_runs": steady,
         "args_time_iterations": args.time_iterations}
    R["total_s"] = round(time.perf_counter() - T0, 1)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(R, indent=1))

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m_all = model.n_edges
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    for ax, t in zip(axes, GROUPS):
        for name, c in curves.items():
            ax.semilogy(range(len(c)), [r[t]["rms"] for r in c], "-" if "gs" in name else "--",
                        marker="o" if "gs" in name else "s", ms=3, label=name)
        ax.semilogy(range(len(thesis)), [r[t]["rms"] for r in thesis], "k:", marker="x",
                    label=f"jacobi {n_m} muscle / {n_t} tendon, omega={omega:g}")
        ax.axhline(target_res[t]["rms"], color="grey", lw=0.6)
        ax.set_title(f"{t} edges ({R['mesh']['edges_per_tissue'].get(t, m_all):,})")
        ax.set_xlabel("iteration")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("RMS |L - L0| / L0")
    axes[2].legend(fontsize=7)
    fig.suptitle(f"CDM residual from one prediction: {model.n_vertices:,} vertices, "
                 f"{args.preset}, phase {phase:.2f}")
    fig.tight_layout()
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=110)
    md = markdown(R)
    print(md)
    if args.update_docs:
        update_docs(md, args.docs, SECTION, "python scripts/residuals.py --update-docs")
        log(f"updated {args.docs}")
    log(f"wrote {args.json} and {args.png} in {R['total_s']} s")
    return 0


def markdown(R: dict) -> str:
    from bench import provenance

    mach, m, tm = R["machine"], R["mesh"], R["timing"]
    n_m, n_t = R["thesis_schedule"]
    thesis = R["thesis_jacobi_curve"][-1]
    L = [provenance(mach, "scripts/residuals.py", R["argv"])
         + f" CPU backend, f32, {R['threads']} threads.", "",
         f"Setup: the procedural mesh at {m['vertices']:,} vertices ({m['edges_per_tissue']['muscle']:,} "
         f"muscle and {m['edges_per_tissue']['tendon']:,} tendon edges), `{R['preset']}` with "
         f"`solver.constraints: {R.get('constraints', 'cdm')}` (the thesis's CDM, which both "
         f"solvers here relax), dt {R['dt']:g} s. One prediction (forces and Verlet, before the CDM) at mid-inspiration of "
         f"the second breath (step {R['prediction']['step']}, phase {R['prediction']['phase']:.3f}, "
         f"drive {R['prediction']['drive']:.2f}) is relaxed by each solver from the same start; the "
         "residual is |L - L0| / L0 over the edges of each tissue. Iterations relax every tissue, "
         f"except the thesis schedule ({n_m} muscle + {n_t} tendon Jacobi iterations, muscle edges "
         f"in the first {n_m} only). The greedy colouring (largest degree first) has "
         f"{R['colouring']['n_colours']} colours (sizes {', '.join(map(str, R['colouring']['sizes']))}); "
         f"a Gauss-Seidel sweep is one launch of one parallel loop per colour. Plot: "
         "`out/residuals.png`; "
         "numbers: `out/residuals.json`.", ""]
    names = list(R["curves"])
    L.append("RMS residual (max in brackets) after k iterations, muscle / tendon / all edges:")
    L.append("")
    L.append("| k | " + " | ".join(names) + " |")
    L.append("| --- | " + " | ".join(["---"] * len(names)) + " |")
    for k in [0, 1, 2, 3, 4, 5, 6, 8, 10, 15, 20]:
        if k >= len(R["curves"][names[0]]):
            continue
        cells = []
        for nm in names:
            r = R["curves"][nm][k]
            cells.append(" / ".join(f"{r[t]['rms']:.4f} ({r[t]['max']:.2f})" for t in GROUPS))
        L.append(f"| {k} | " + " | ".join(cells) + " |")
    L.append("")
    L.append(f"The thesis's Jacobi schedule ({n_m} muscle / {n_t} tendon, omega "
             f"{R['omega']:g}) ends at RMS {thesis['muscle']['rms']:.4f} (muscle), "
             f"{thesis['tendon']['rms']:.4f} (tendon) and {thesis['all']['rms']:.4f} (all); max "
             f"{thesis['muscle']['max']:.3f}, {thesis['tendon']['max']:.3f} and "
             f"{thesis['all']['max']:.3f}.")
    L.append("")
    start = R["curves"][names[0]][0]
    L.append(f"From this one prediction that is no target: it starts at RMS {start['muscle']['rms']:.4f} "
             f"/ {start['tendon']['rms']:.4f} / {start['all']['rms']:.4f}, so the thesis schedule "
             "changes it by well under 1% (the muscle residual even rises: the last, tendon-only "
             "iterations pull on the muscle edges at the tendon's rim). The residual of a state "
             "that earlier steps relaxed is mostly the strain it already carries, which a few "
             "iterations hardly change, and zero Gauss-Seidel iterations would already \"match\" "
             f"within {R['match_tolerance']:.1%} (`iterations_to_match_thesis` and "
             "`gs_schedules` in the JSON). The whole runs below answer the question instead; "
             "from the prediction, the useful number is how much of the start's residual each "
             "solver removes.")
    L.append("")
    L.append("Share of the start's RMS residual (all edges) removed, coloured Gauss-Seidel over "
             "Jacobi at the same omega:")
    L.append("")
    for k, v in R["reduction_gs_vs_jacobi"].items():
        ratio = "-" if v["ratio"] is None else f"{v['ratio']:.2f}x"
        L.append(f"- {k}: Jacobi {v['jacobi']:.2e}, GS {v['gs']:.2e} ({ratio})")
    L.append("")
    if R.get("whole_runs"):
        ref = R["whole_runs"][0]
        L.append("")
        L.append(f"Whole runs from rest to the same instant (step {R['prediction']['step']}), one "
                 "per schedule: the state's RMS residual per tissue, the mean caudal displacement "
                 "of the free vertices and the largest displacement, against the first row; "
                 "steps/s of the whole run (Python loop, compilation of the first run included):")
        L.append("")
        L.append("| solver | muscle / tendon | omega | RMS muscle / tendon / all | mean caudal mm "
                 "(vs first) | max displacement mm | steps/s |")
        L.append("| --- | --- | --- | --- | --- | --- | --- |")
        for r in R["whole_runs"]:
            if r["ok"] is not True:
                L.append(f"| {r['solver']} | {r['muscle']} / {r['tendon']} | {r['omega']:g} | "
                         f"diverged: {r['ok']} | | | |")
                continue
            rel = r["mean_caudal_mm"] / ref["mean_caudal_mm"] - 1 if ref["mean_caudal_mm"] else 0
            L.append(f"| {'Jacobi' if r['solver'] == 'jacobi' else 'coloured GS'} | "
                     f"{r['muscle']} / {r['tendon']} | {r['omega']:g} | "
                     + " / ".join(f"{r['residual'][t]['rms']:.4f}" for t in GROUPS)
                     + f" | {r['mean_caudal_mm']:.3f} ({rel:+.1%}) | "
                     f"{r['max_displacement_mm']:.2f} | {r['steps_per_s']:.0f} |")
    L.append("")
    nc = R["colouring"]["n_colours"]
    L.append(f"Time per iteration, every tissue active ({R['threads']} threads; blocks of "
             f"{R['args_time_iterations']} iterations of each solver alternating, best and median "
             f"of {tm['rounds']}): Jacobi {tm['jacobi_s_per_iteration'] * 1e3:.3g} ms "
             f"(median {tm['jacobi_median_s'] * 1e3:.3g}; 1 launch, 1 parallel loop), coloured "
             f"Gauss-Seidel {tm['gs_s_per_iteration'] * 1e3:.3g} ms (median "
             f"{tm['gs_median_s'] * 1e3:.3g}; 1 launch, {nc} parallel loops): "
             f"{tm['gs_over_jacobi']:.2g}x Jacobi's (median "
             f"{tm['gs_over_jacobi_median']:.2g}x).")
    # the verdict, from the numbers above
    # a share of the residual removed only where both solvers removed some: a ratio of
    # two increases (a run too short to settle) is no gain
    ratios = [v["ratio"] for v in R["reduction_gs_vs_jacobi"].values()
              if v["ratio"] and v["jacobi"] > 0 and v["gs"] > 0]
    grew = [k for k, v in R["reduction_gs_vs_jacobi"].items()
            if v["jacobi"] <= 0 or v["gs"] <= 0]
    if grew:
        L.append("")
        L.append("In " + ", ".join(grew) + " a solver's iterations raised the RMS "
                 "residual instead of lowering it, so those give no ratio of the residual "
                 "removed (and no verdict where none is left).")
    runs = {(r["solver"], r["muscle"], r["tendon"], r["omega"]): r for r in R.get("whole_runs", [])
            if r["ok"] is True}
    w = R["omega"]
    jac = runs.get(("jacobi", n_m, n_t, w))
    if ratios and jac:
        L.append("")
        all_j = jac["residual"]["all"]["rms"]
        parts = [f"**Verdict.** Per iteration, coloured Gauss-Seidel removes {min(ratios):.2f}-"
                 f"{max(ratios):.2f}x as much of the residual as Jacobi at the same omega: with "
                 "the thesis's correction (each vertex moves by omega over its edge count times "
                 "the sum of w_i / (w_i + w_j) corrections) both are heavily damped, and the "
                 "residual left is the smooth strain that local sweeps remove slowly."]
        same = runs.get(("gs", n_m, n_t, w))
        if same:
            rel = same["residual"]["all"]["rms"] / all_j - 1
            parts.append(f"Over a whole run, Gauss-Seidel with the same {n_m} muscle / {n_t} "
                         f"tendon sweeps ends with an RMS residual {rel:+.1%} from Jacobi's, so "
                         f"\"{n_m + n_t} relaxations\" stand for about the same stiffness with "
                         "either solver: keep the counts when switching.")
        fewer = [r for k, r in runs.items() if k[0] == "gs" and max(k[1], k[2]) < max(n_m, n_t)]
        if fewer:
            best = min(fewer, key=lambda r: r["residual"]["all"]["rms"])
            rel = best["residual"]["all"]["rms"] / all_j - 1
            jf = [r for k, r in runs.items() if k[0] == "jacobi" and max(k[1], k[2]) < max(n_m, n_t)]
            jtxt = "".join(f"; Jacobi {r['muscle']} / {r['tendon']}: "
                           f"{r['residual']['all']['rms'] / all_j - 1:+.1%}" for r in jf)
            parts.append(f"With fewer sweeps Gauss-Seidel does not get there: the closest run, "
                         f"{best['muscle']} / {best['tendon']} at omega {best['omega']:g}, ends "
                         f"{rel:+.1%} from it{jtxt}.")
        pays = tm["gs_over_jacobi"] <= min(ratios)
        parts.append(f"A Gauss-Seidel sweep costs {tm['gs_over_jacobi']:.2g}x a Jacobi one on "
                     f"these {R['threads']} threads ({nc} parallel loops instead of 1, each "
                     "waking the threads), so it "
                     + ("pays for its cost here, at the least gain measured. "
                        if pays else "does not pay here. ") + "Where a loop is cheap next "
                     "to its work (much larger meshes, a GPU; not measured here) the cost gap "
                     "narrows, and the gain per iteration measured above "
                     f"({min(ratios):.2f}-{max(ratios):.2f}x) would be what is left.")
        L.append(" ".join(parts))
    return "\n".join(L)


if __name__ == "__main__":
    sys.exit(main())
