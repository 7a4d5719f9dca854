"""The ``taichi-diaphragm`` command line: a thin layer over the Python API."""
from __future__ import annotations

import argparse
import errno
import math
import os
import sys
from pathlib import Path

from .backend import ARCHES, PRECISIONS

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3
EXIT_WRITE_FAILED = 4
EXIT_INTERRUPTED = 130  # Ctrl-C; SIGTERM gives 128 + 15 = 143
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: the reader of stdout went away


def _fail(msg: str, code: int = EXIT_BAD_INPUT) -> int:
    print(f"taichi-diaphragm: error: {msg}", file=sys.stderr, flush=True)
    return code


def cmd_presets(args) -> int:
    """A line a preset: its name first (for scripts), the driver (the breathing mode
    and force, or the lung model's ventilation mode and settings), the period, and
    its description. With a preset (name or file): each of its parameters, the key
    that a preset file and ``--set`` take, its value, what is allowed and what it is."""
    from .config import PresetError, list_presets, load_preset, parameter_rows
    from .report import drive_mode, ventilator_settings

    if args.preset:
        try:
            p = load_preset(args.preset)
        except PresetError as exc:
            return _fail(str(exc))
        import textwrap

        print(f"{p.name}: {p.description}")
        for key, value, allowed, doc in parameter_rows(p):
            if key not in ("name", "description"):
                print(f"\n{key} = {value}   ({allowed})")
                print(textwrap.fill(doc, 88, initial_indent="    ",
                                    subsequent_indent="    "))
        return 0
    for name in list_presets():
        try:
            p = load_preset(name)
        except PresetError as exc:
            print(f"{name:24s} (invalid: {exc})")
            continue
        b, v = p.breathing, p.ventilation
        mode = drive_mode(p)
        drive = f"F={b.breath_force:g} N" if v.mode == "none" else ventilator_settings(v)
        period = f"T={b.period:g} s"
        print(f"{name:24s} {mode:21s} {period:9s} {drive}  - {p.description}")
    return 0


def _above_zero(convert, what: str, zero: str | None = None):
    """An argparse type: ``convert`` of the text, refused unless finite and above 0, or
    0 too where ``zero`` says what 0 means."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            value = math.nan
        if not (value > 0 or zero and value == 0) or not math.isfinite(value):
            allowed = f", 0 ({zero}) or above" if zero else " above 0"
            raise argparse.ArgumentTypeError(f"expected {what}{allowed}, got {text!r}")
        return value
    return parse


_positive_mm = _above_zero(float, "a length in mm")
_positive_breaths = _above_zero(float, "a number of breaths")
_positive_count = _above_zero(int, "a whole number")
_remesh_edge = _above_zero(float, "a length in mm", zero="no remeshing")


def _view_size(text: str) -> int:
    """An argparse type: the side of one rendered view in pixels, 64-4096 (three views
    side by side stay within a Vulkan image's usual 16384)."""
    try:
        side = int(text)
    except ValueError:
        side = 0
    if not 64 <= side <= 4096:
        raise argparse.ArgumentTypeError(f"expected a whole number of pixels, 64-4096, "
                                         f"got {text!r}")
    return side


def _out_path(text: str) -> str:
    """An argparse type: a path that is not empty (an empty one would mean the current
    folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty one")
    return text


def _window_size(text: str) -> tuple[int, int]:
    """An argparse type: WIDTHxHEIGHT in pixels, each 64-16384."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, e.g. 1280x800, "
                                         f"got {text!r}") from None
    if not (64 <= w <= 16384 and 64 <= h <= 16384):
        raise argparse.ArgumentTypeError(f"expected a width and a height of 64-16384 pixels, "
                                         f"got {text!r}")
    return w, h


def _inputs(args):
    """(params, mesh, context meshes) from --preset with its --set changes (each said
    on stdout), --mesh (or the embedded default), --bones and --lungs; raises
    PresetError or MeshError with what to fix."""
    from .config import apply_overrides, load_preset
    from .mesh.io import load_context_meshes, load_mesh
    from .runner import default_mesh

    params, changes = apply_overrides(load_preset(args.preset), args.overrides or ())
    for key, old, new in changes:
        print(f"taichi-diaphragm: --set {key} = {new} (the preset has {old})")
    mesh = load_mesh(args.mesh) if args.mesh else default_mesh()
    _warn_of(mesh)
    return params, mesh, load_context_meshes(args.bones, args.lungs)


def _warn_of(mesh, links: bool = True) -> None:
    """Print :func:`~taichi_diaphragm.mesh.io.mesh_warnings` of ``mesh`` on stderr
    (``links``: as the function's, False for a mesh loaded unlinked to be drawn)."""
    from .mesh.io import mesh_warnings

    for said in mesh_warnings(mesh, links):
        print(f"taichi-diaphragm: warning: {said}", file=sys.stderr)


#: run's options that only change the PNG frames, by their argparse dest
FRAME_OPTIONS = ("colour", "disp_max", "view", "bones", "lungs")


def _ignored_options(args, params) -> list[str]:
    """Warnings, one a line, for what ``run`` was given that would do nothing: the frame
    options with --no-frames, --disp-max with the frames coloured by region, and a
    ``ventilation.*`` key set by the preset or ``--set`` with ventilation.mode none
    (:func:`~taichi_diaphragm.config.ignored_ventilation`). An option at its default
    value is taken as not given."""
    from .config import ignored_ventilation

    defaults = vars(build_parser().parse_args(["run", "--out", "."]))
    given = [f"--{d.replace('_', '-')}" for d in FRAME_OPTIONS
             if getattr(args, d) != defaults[d]]
    said = []
    if args.no_frames and given:
        said.append(f"{', '.join(given)} only change{'s' * (len(given) == 1)} the frames, "
                    "and --no-frames writes none: ignored")
    elif args.colour != "displacement" and args.disp_max != defaults["disp_max"]:
        said.append(f"--disp-max {args.disp_max:g} has no effect without --colour "
                    f"displacement (the frames are coloured by {args.colour}): ignored")
    unused = ignored_ventilation(params)
    if unused:
        said.append(f"{', '.join(unused)} (set by the preset or --set): ignored: with "
                    "ventilation.mode none the lung model is off and the breath force "
                    "drives the run, so no ventilation.* key but the mode does anything; "
                    "set ventilation.mode to use them")
    return said


def cmd_run(args) -> int:
    import shlex

    from .atomic import OutputError, WriteError
    from .backend import BackendError, init_backend
    from .config import PresetError
    from .mesh.bundle import MeshError
    from .runner import check_run_dir

    try:
        check_run_dir(args.out, args.overwrite)
    except OutputError as exc:
        return _fail(str(exc))
    try:
        params, mesh, context = _inputs(args)
    except (PresetError, MeshError) as exc:
        return _fail(str(exc))
    refused = _frame_every_refusal(args, params)
    if refused:
        return _fail(refused)
    for said in _ignored_options(args, params):
        print(f"taichi-diaphragm: warning: {said}", file=sys.stderr)
    try:
        init_backend(args.arch, args.precision)
    except BackendError as exc:
        return _fail(str(exc))
    if not args.no_frames:
        from .ggui import VulkanUnavailable, check_vulkan

        try:
            check_vulkan()
        except VulkanUnavailable as exc:
            return _fail(str(exc))
    from .sim import Simulation
    from .stability import UnstableTimeStep

    try:
        sim = Simulation(mesh, params, arch=args.arch, precision=args.precision,
                         warn=lambda m: print(f"taichi-diaphragm: {m}", file=sys.stderr))
    except (UnstableTimeStep, MeshError, PresetError) as exc:
        return _fail(str(exc))
    spb = params.steps_per_breath
    n_steps = _run_steps(args, params)
    frame_every = args.frame_every or max(1, round(spb / 40))  # None: 40 a breath
    out = Path(args.out)
    linked = mesh.linked_fraction()  # what the links give, not what the meta says
    linked_s = f" ({100 * linked:.1f}% of bottom vertices linked)" if linked is not None else ""
    from .report import drive_line, drive_mode

    drive = (f"breath force {params.breathing.breath_force:g} N = "
             f"{sim.equivalent_pressure_cmH2O:.2f} cmH2O on "
             f"{sim.model.loaded_area_mm2 / 100:.0f} cm^2"
             if params.ventilation.mode == "none" else drive_line(params))  # the lung model's
    print(f"taichi-diaphragm: preset {params.name} ({drive_mode(params)}), mesh "
          f"{mesh.name}: {mesh.n_vertices} vertices, {sim.model.n_edges} springs{linked_s}; "
          f"T = {params.breathing.period:g} s = {spb:g} steps of dt = {params.solver.dt:g} s; "
          f"{drive}")
    from .runner import run
    from .signals import RunSignals, ignoring_signals

    displacement = args.colour == "displacement" and not args.no_frames
    # From the line that says where the run writes, Ctrl-C and SIGTERM are a request to
    # stop (RunSignals, handed to the run). Once the run has finalised its files, one
    # more is only noted, not a traceback in the lines below, and as the command line's
    # own process, one in its shutdown after them is ignored: the outputs are final,
    # and the exit status says how the run ended.
    with ignoring_signals("finishing (please wait)",
                          until_exit=getattr(args, "ends_process", False)):
        with RunSignals() as signals:
            print(f"taichi-diaphragm: writing to {out.resolve()}", flush=True)
            if displacement:
                print(f"taichi-diaphragm: frames coloured by displacement from rest, "
                      f"viridis from 0 to {args.disp_max:g} mm (--disp-max), clipped above")
            try:
                res = run(sim, params, out, n_steps, frame_every, frames=not args.no_frames,
                          colour=args.colour, disp_max_mm=args.disp_max, view=args.view,
                          progress=not args.no_progress, context_meshes=context,
                          overwrite=args.overwrite,
                          command=shlex.join(["taichi-diaphragm", *args.argv]),
                          signals=signals)
            except OutputError as exc:
                return _fail(str(exc))
            except WriteError as exc:  # params.yaml, metrics.csv or status.yaml at the start
                return _fail(f"{exc}; nothing was simulated", EXIT_WRITE_FAILED)
        return _said_run(res, args, sim, out, displacement)


def _run_steps(args, params) -> int:
    """The steps ``run`` takes: --steps, or those that end --breaths breaths."""
    return args.steps if args.steps is not None else params.steps_for_breaths(args.breaths)


def _frame_every_refusal(args, params) -> str | None:
    """Why --frame-every is refused, with what to give instead: for a run of a whole
    breath or more, a spacing over half a breath leaves some breath with fewer than the
    2 frames its excursion is measured over (over a whole breath, with none), which
    breaths.csv would leave out and the summary could not give. None where it is fine
    (or not given: the default saves 40 frames a breath)."""
    spb = params.steps_per_breath
    if args.frame_every is None or _run_steps(args, params) < spb or 2 * args.frame_every <= spb:
        return None
    return (f"--frame-every {args.frame_every} is more than half a breath "
            f"({spb:g} steps: T = {params.breathing.period:g} s at dt = "
            f"{params.solver.dt:g} s), so a breath would get fewer than the 2 frames its "
            f"excursion is measured over; give --frame-every {max(1, int(spb // 2))} or "
            f"less (the default, {max(1, round(spb / 40))}, saves 40 frames a breath)")


def _effort(v: dict, mode: str) -> str:
    """The patient's effort of the figures ``v`` in ventilation mode ``mode`` in one
    phrase (:func:`~taichi_diaphragm.breaths.muscle_effort`); without one, what that
    means in the mode (:func:`~taichi_diaphragm.report.no_effort`)."""
    from .report import no_effort

    if v["peak_muscle_pressure"] <= 0.0:
        return f"none ({no_effort(mode)})"
    return (f"peak muscle pressure {v['peak_muscle_pressure']:.1f} cmH2O; inspiratory work "
            f"of breathing {v['muscle_work_J_per_L']:.2f} J/L, {v['muscle_work_J_per_min']:.1f} "
            f"J/min; pressure-time product {v['pressure_time_product_per_min']:.0f} "
            "cmH2O s/min")


def _thickening(s: dict, params) -> tuple[str, str | None]:
    """run's line on the zone of apposition, its thickness (the mesh's) and thickening
    fraction, and a note on what the fraction means where the patient's muscle makes
    the breath (:func:`~taichi_diaphragm.breaths.patient_breathes`) and it is below the
    cut-off of dysfunction; a passive patient's diaphragm does not contract, so there
    it needs none."""
    from .breaths import THICKENING_FRACTION_BAND, THICKENING_FRACTION_CUTOFF, \
        patient_breathes

    tf = s["zoa_thickening_fraction"]
    line = (f"right zone of apposition (midaxillary): wall {s['zoa_thickness_mm']:.2f} mm "
            "thick at end-expiration (the mesh's sheet spacing; tissues.muscle.thickness "
            f"sets mass and stiffness), thickening fraction {tf:.1%}")
    if not patient_breathes(params) or tf >= THICKENING_FRACTION_CUTOFF:
        return line, None
    lo, hi = THICKENING_FRACTION_BAND
    return line, (f"a thickening fraction under {THICKENING_FRACTION_CUTOFF:.0%} reads as "
                  f"diaphragm dysfunction on ultrasound, and {100 * lo:.0f}-{hi:.0%} went "
                  "with a stable thickness under ventilation; this model's muscle is "
                  "passive, so it thins as it is loaded instead of thickening as it "
                  "contracts (README, Known limits)")


def _said_run(res, args, sim, out: Path, displacement: bool) -> int:
    """cmd_run's last lines: what the run did and where, and its exit code."""
    from .runner import saved
    from .text import plural, seconds

    s = res.summary
    # no rate where no step ran (stopped before its first, or a failure at the start)
    rate = (f"{res.steps / res.physics_s:.0f} physics steps/s on {sim.backend}"
            if res.steps and res.physics_s > 0 else f"no step ran, on {sim.backend}")
    print(f"taichi-diaphragm: {res.status}: {plural(res.steps, 'step')}, "
          f"{saved(res.frames, not args.no_frames)} in {seconds(res.wall_s)} s ({rate})")
    if s.get("unmeasured"):
        print(f"taichi-diaphragm: dome excursion n/a: {s['unmeasured']}")
    elif s:
        span = (f"breath {s['breath']}, the last complete one" if s["breath"] else
                f"the whole {seconds(s['time_s'])} s run, less than one breath")
        print(f"taichi-diaphragm: dome excursion over {span}: right "
              f"{s['dome_excursion_right_mm']:.1f} mm, left {s['dome_excursion_left_mm']:.1f} mm; "
              f"displaced volume {s['displaced_volume_mL']:.0f} mL")
        if "zoa_thickening_fraction" in s:
            line, said = _thickening(s, sim.params)
            print(f"taichi-diaphragm: {line}")
            if said:
                print(f"taichi-diaphragm: note: {said}")
        if "ventilation" in s:
            v, mode = s["ventilation"], sim.params.ventilation.mode
            pressures = ", ".join(f"{label} {v[key]:{fmt}}" for label, key, fmt in (
                ("PEEP" if mode != "cpap" else "CPAP", "peep_cmH2O", "g"),
                ("intrinsic PEEP", "intrinsic_peep_cmH2O", ".1f"),
                ("total PEEP", "total_peep_cmH2O", ".1f"),
                ("plateau", "plateau_cmH2O", ".1f"),
                ("driving", "driving_pressure_cmH2O", ".1f"),
                ("peak airway", "peak_airway_cmH2O", ".1f")) if key in v)
            # a complete breath's figures come from every step, a shorter run's frames
            over = ("the same breath, every step" if v.get("every_step") else
                    f"the same {'breath' if s['breath'] else 'run'}, over its frames")
            print(f"taichi-diaphragm: lung model, {over}: tidal volume "
                  f"{v['tidal_volume_mL']:.0f} mL ({v['tidal_volume_mL_per_kg']:.1f} mL/kg PBW), "
                  + (f"diaphragm {v['diaphragm_share']:.0%} of it"
                     if v["diaphragm_share"] == v["diaphragm_share"] else
                     "no diaphragm share (no tidal volume)")
                  + (f"; {pressures} cmH2O" if pressures else ""))
            print(f"taichi-diaphragm: patient effort: {_effort(v, mode)}")
    for said in s.get("notes", []):
        print(f"taichi-diaphragm: note: {said}")
    if res.frames < 2:
        print(f"taichi-diaphragm: note: no dome.png: a plot needs 2 frames, and the run "
              f"saved {res.frames}")
    if displacement and res.above_scale > 0.2:
        fit = 10.0 * math.ceil(res.displacement_p95_mm / 10.0)
        print(f"taichi-diaphragm: note: in one frame {100 * res.above_scale:.0f}% of the "
              f"wall moved more than the colour scale's {args.disp_max:g} mm, and those "
              f"parts saturate; --disp-max {fit:g} fits 95% of it")
    print(f"taichi-diaphragm: output in {out.resolve()}", flush=True)
    if res.status == "failed":
        return _fail(res.message, EXIT_WRITE_FAILED)
    if res.status == "diverged":
        return _fail(res.message, EXIT_DIVERGED)
    if res.status == "interrupted":
        print(f"taichi-diaphragm: {res.message}; the {saved(res.frames, not args.no_frames)} "
              f"written {'is' if res.frames == 1 else 'are'} complete", file=sys.stderr)
        return 128 + res.signum if res.signum else EXIT_INTERRUPTED
    return 0


def cmd_gui(args) -> int:
    from .atomic import OutputError, check_output_dir, check_output_file
    from .backend import BackendError, init_backend
    from .config import PresetError
    from .gui.app import App, NoDisplay, check_display
    from .gui.script import load_script
    from .mesh.bundle import MeshError
    from .ggui import VulkanUnavailable, check_vulkan
    from .signals import STOPPED_BY, interrupting_signals

    try:
        check_display()
    except NoDisplay as exc:
        return _fail(str(exc))
    try:
        params, mesh, context = _inputs(args)
        script = load_script(args.script) if args.script else None
        check_output_dir(args.save_dir, "--save-dir")
        if args.dump:
            check_output_file(args.dump, "--dump", ".yaml")
    except (PresetError, MeshError, OutputError) as exc:
        return _fail(str(exc))
    try:
        init_backend(args.arch, "f32")
        check_vulkan()
    except (BackendError, VulkanUnavailable) as exc:
        return _fail(str(exc))
    from .sim import Simulation
    from .stability import UnstableTimeStep

    try:
        sim = Simulation(mesh, params, arch=args.arch,
                         warn=lambda m: print(f"taichi-diaphragm: {m}", file=sys.stderr))
    except (UnstableTimeStep, MeshError, PresetError) as exc:
        return _fail(str(exc))
    app = App(sim, params, res=args.res, save_dir=Path(args.save_dir),
              steps_per_frame=args.steps_per_frame, script=script, mesh_path=args.mesh,
              context_meshes=context, max_fps=args.max_fps)
    with interrupting_signals() as signals:
        try:
            frames = app.run(max_frames=args.frames, dump=args.dump)
        except KeyboardInterrupt:
            print(f"taichi-diaphragm: gui {STOPPED_BY.get(signals.signum, 'stopped')} after "
                  f"{app.frame} frames" + (f"; the state is in {args.dump}" if args.dump
                                           else ""), file=sys.stderr)
            return 128 + (signals.signum or 2)
    print(f"taichi-diaphragm: gui closed after {frames} frames")
    return 0


def _say_step(line: str) -> None:
    """A step of a long command, on stderr (stdout holds its report)."""
    print(f"taichi-diaphragm: {line}", file=sys.stderr, flush=True)


def cmd_mesh_prepare(args) -> int:
    from .atomic import OutputError, check_output_file
    from .mesh.bundle import MeshError

    try:  # before the remeshing, which can take minutes
        out = check_output_file(args.out, "--out", suffix=".npz")
    except OutputError as exc:
        return _fail(str(exc))
    if out.exists() and not args.overwrite:
        return _fail(f"--out {out}: the file exists (a bundle, perhaps with regions painted "
                     "in the GUI, which preparing again would lose); give a new path, or "
                     "add --overwrite to replace it")
    try:
        from .mesh.prepare import format_report, prepare_mesh

        mesh, report = prepare_mesh(args.input, bones_dir=args.bones, lungs=args.lungs,
                                    target_edge_mm=args.target_edge, progress=_say_step)
    except MeshError as exc:
        return _fail(str(exc))
    print(format_report(report))
    _warn_of(mesh)
    try:
        mesh.save(out)
    except OSError as exc:
        return _fail(f"{out}: could not write the bundle ({exc})")
    print(f"taichi-diaphragm: prepared in {report['seconds']:.1f} s; bundle written to "
          f"{out.resolve()}", flush=True)
    return 0


#: mesh show's views, left to right; the renderer names each in its corner, with where
#: the patient's sides are (views.view_caption), which a region map alone does not say
MESH_SHOW_VIEWS = ("anterior", "superior", "left")
#: a caption box (the legend, then the view's name) that would cover more than this
#: share of a view is left out: the mesh cannot be framed clear of it, and it would
#: hide the mesh
CAPTION_AREA_MAX = 0.4
VIEW_SIZE = 480   #: mesh show's default --size, which has room for every caption


def cmd_mesh_show(args) -> int:
    import numpy as np

    from .backend import BackendError, init_backend
    from .atomic import OutputError, WriteError, check_output_file
    from .mesh.bundle import MeshError
    from .mesh.io import load_context_meshes, load_mesh
    from .mesh.prepare import format_regions, region_table
    from .colours import colour_by_region, context_colour, legend_for_regions
    from .ggui import VulkanUnavailable, check_vulkan
    from .png import write_png
    from .render import BlankFrame, Renderer

    given = args.out is not None
    out = Path(args.out) if given else Path(args.bundle).with_suffix(".png")
    try:
        check_output_file(args.out if given else out, "--out" if given else "--out (default)",
                          suffix=".png")
    except OutputError as exc:
        return _fail(str(exc))
    try:
        mesh = load_mesh(args.bundle, link=False, simulate=False)
        _warn_of(mesh, links=False)   # drawn, not simulated: a surface is not linked
        ctx = load_context_meshes(args.bones, args.lungs)
    except MeshError as exc:
        return _fail(str(exc))
    print(f"taichi-diaphragm: {mesh.name}: {mesh.n_vertices} vertices, {len(mesh.faces)} faces")
    print(format_regions(region_table(mesh)))
    try:
        init_backend("cpu", "f32", quiet=True)
        check_vulkan()
    except (BackendError, VulkanUnavailable) as exc:
        return _fail(str(exc))
    colours = colour_by_region(mesh.region)
    # the legend once, in the first view: the colours are the same in all three
    legend = legend_for_regions(mesh.region, join_ribs=True)
    legend += [(what, context_colour(ctx[k][2]))
               for what, k in (("bones", 0), ("lungs", -1)) if getattr(args, what)]
    images, left_out = [], []
    try:
        with Renderer(mesh.faces, mesh.n_vertices, res=(args.size, args.size),
                      context_meshes=ctx or None) as r:
            r.show_attachments = False
            for k, view in enumerate(MESH_SHOW_VIEWS):  # each captioned with its view

                def covers(said):
                    w, h = r.caption_size("", said, view)
                    return w * h > CAPTION_AREA_MAX * args.size ** 2

                said = legend if k == 0 else ()
                if said and covers(said):         # the legend would hide the mesh
                    left_out.append("the legend")
                    said = ()
                if covers(()):                    # so would the view's name
                    left_out.append(f"the {view} view's caption")
                    images.append(r.render(mesh.vertices, colours, view=view))
                else:
                    images.append(r.render(mesh.vertices, colours, view=view, caption="",
                                           legend=said))
    except (VulkanUnavailable, BlankFrame) as exc:
        return _fail(f"{out} not written: {exc}" if isinstance(exc, BlankFrame) else str(exc))
    try:
        write_png(out, np.concatenate(images, axis=1))
    except WriteError as exc:
        return _fail(str(exc), EXIT_WRITE_FAILED)
    if left_out:
        print(f"taichi-diaphragm: note: at --size {args.size} "
              f"{', '.join(left_out[:-1]) + ' and ' if len(left_out) > 1 else ''}"
              f"{left_out[-1]} would cover over {CAPTION_AREA_MAX:.0%} of the view, and "
              f"{'is' if len(left_out) == 1 else 'are'} left out; the default --size, "
              f"{VIEW_SIZE}, has room for all")
    print(f"taichi-diaphragm: anterior, superior and left views written to {out.resolve()}")
    return 0


def cmd_report(args) -> int:
    from .atomic import OutputError, WriteError
    from .report import ReportError, make_report, status_note
    from .runner import read_status

    try:
        md = make_report(args.run_dir)
    except (ReportError, OutputError) as exc:
        return _fail(str(exc))
    except WriteError as exc:
        return _fail(f"{exc}; the report is incomplete", EXIT_WRITE_FAILED)
    print(f"taichi-diaphragm: report written to {md} (plots beside it)")
    note = status_note(read_status(args.run_dir), detail=False)
    if note:
        print(f"taichi-diaphragm: note: {note}; report.md says so at the top, with why")
    return 0


def cmd_export(args) -> int:
    from .atomic import OutputError, WriteError
    from .export import export_run
    from .report import ReportError
    from .text import plural

    try:
        pvd = export_run(args.run_dir, every=args.every, progress=not args.no_progress)
    except (ReportError, OutputError) as exc:
        return _fail(str(exc))
    except WriteError as exc:
        return _fail(f"{exc}; an earlier export there is kept as it was", EXIT_WRITE_FAILED)
    n = pvd.read_text().count("<DataSet ")
    print(f"taichi-diaphragm: {plural(n, 'frame')} exported to {pvd.parent}; open {pvd.name} "
          "in ParaView, a time series of the wall at each frame's positions, to colour by "
          "displacement_magnitude_mm, cranio_caudal_mm or region")
    return 0


def cmd_compare(args) -> int:
    from .atomic import OutputError, WriteError
    from .compare import compare_runs
    from .report import ReportError

    try:
        md = compare_runs(args.run_dirs, args.out)
    except (ReportError, OutputError) as exc:
        return _fail(str(exc))
    except WriteError as exc:
        return _fail(f"{exc}; the comparison is incomplete", EXIT_WRITE_FAILED)
    print(f"taichi-diaphragm: {len(args.run_dirs)} runs compared in {md} (compare.csv and "
          "compare.png beside it)")
    return 0


def cmd_validate(args) -> int:
    from .atomic import WriteError
    from .backend import BackendError, init_backend
    from .config import PresetError, list_presets
    from .mesh.io import load_mesh
    from .text import figure, plural
    from .validate import (ValidationInterrupted, check_validation_dir, load_presets, tally,
                           validate)

    try:
        check_validation_dir(args.out, args.overwrite)
        overrides = args.overrides or ()
        if args.presets or overrides:  # every name and --set, before anything runs
            load_presets(args.presets or list_presets(), overrides)
        mesh = load_mesh(args.mesh) if args.mesh else None
        if mesh is not None:
            _warn_of(mesh)
        init_backend(args.arch, "f32")
        rows = validate(Path(args.out), args.presets, args.breaths, args.arch, mesh=mesh,
                        overwrite=args.overwrite, overrides=overrides)
    except ValidationInterrupted as exc:
        where = (f"the tables of the {plural(len(exc.done), 'preset')} finished are in "
                 f"{Path(args.out).resolve()}, marked partial" if exc.done else
                 "no preset had finished, nothing was written")
        print(f"taichi-diaphragm: validation interrupted after {len(exc.done)} of "
              f"{len(exc.done) + len(exc.pending)} presets; {where}", file=sys.stderr)
        return 128 + exc.signum if exc.signum else EXIT_INTERRUPTED
    except WriteError as exc:
        return _fail(str(exc), EXIT_WRITE_FAILED)
    except (BackendError, PresetError, ValueError) as exc:  # a MeshError, an unstable dt,
        return _fail(str(exc))                              # an unusable --out
    t = tally(rows)   # the model's values apart from the checks of its own inputs
    print(f"taichi-diaphragm: validation written to {Path(args.out).resolve()}: "
          f"{t.summary()}")
    for what, failed in (("outside", t.outside), ("input check fails", t.checks_fail)):
        for r in failed:
            print(f"  {what}: {r['preset']} {r['quantity']} = "
                  f"{figure(r['simulated'], '.3g')} (band {r['lo']:g}-{r['hi']:g} {r['unit']})")
    for r in t.not_run:
        print(f"  {r['preset']}: {r['source']}")
    return 1 if t.outside or t.checks_fail or t.not_run else 0


SET_HELP = ("change one parameter of the preset, by its dotted key in the preset file, "
            "e.g. --set breathing.breath_force=40 --set solver.dt=2.5e-3; repeatable; "
            "checked as a preset is ('taichi-diaphragm presets' lists the presets)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="taichi-diaphragm",
                                 description="Real-time mass-spring diaphragm simulator, with XPBD "
                                             "(default) or the thesis's CDM constraints")
    sub = ap.add_subparsers(dest="command", required=True)
    pr = sub.add_parser("presets", help="list the presets, or one preset's parameters")
    pr.add_argument("preset", nargs="?", metavar="NAME|FILE",
                    help="show every parameter of this preset: its key (for a preset file "
                         "and --set), value, allowed range and meaning")
    pr.set_defaults(func=cmd_presets)
    r = sub.add_parser("run", help="run a preset headless, writing frames and numbers")
    r.add_argument("--preset", default="quiet_breathing", metavar="NAME|FILE",
                   help="preset name or YAML file (default quiet_breathing)")
    r.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE",
                   help=SET_HELP)
    r.add_argument("--mesh", metavar="FILE",
                   help="mesh bundle (.npz) or surface file (PLY, OBJ, STL, GLB)")
    r.add_argument("--arch", choices=ARCHES, default="auto")
    r.add_argument("--precision", choices=PRECISIONS, default="f32")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--breaths", type=_positive_breaths, default=2.0, metavar="N",
                   help="breaths to simulate (default 2)")
    g.add_argument("--steps", type=_positive_count, metavar="N", help="steps to simulate")
    r.add_argument("--frame-every", type=_positive_count, metavar="K",
                   help="steps between saved frames (default: 40 frames a breath)")
    r.add_argument("--no-frames", action="store_true", help="skip PNG frames (no Vulkan needed)")
    r.add_argument("--colour", choices=("region", "displacement"), default="region")
    r.add_argument("--disp-max", type=_positive_mm, default=20.0, metavar="MM",
                   help="top of the displacement colour scale, mm, the same in every "
                        "frame (default 20; a deep breath moves the dome 50-100 mm)")
    r.add_argument("--view", default="oblique",
                   choices=("anterior", "posterior", "left", "right", "superior", "oblique"))
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--bones", metavar="DIR",
                   help="folder of bone meshes drawn as context in the frames")
    r.add_argument("--lungs", metavar="FILE", help="lung mesh drawn as context in the frames")
    r.add_argument("--out", required=True, type=_out_path, metavar="DIR",
                   help="output folder: new or empty, unless --overwrite")
    r.add_argument("--overwrite", action="store_true",
                   help="the --out folder holds a previous run: remove its outputs "
                        "(frames/, metrics.csv, positions.npz, ..., report/) first")
    r.set_defaults(func=cmd_run)
    rp = sub.add_parser("report", help="plots and a markdown summary of a run folder")
    rp.add_argument("run_dir", type=_out_path, metavar="RUN_DIR", help="a folder written by 'run'")
    rp.set_defaults(func=cmd_report)
    ex = sub.add_parser("export", help="a run's frames as VTK files, a time series that "
                                       "ParaView opens")
    ex.add_argument("run_dir", type=_out_path, metavar="RUN_DIR", help="a folder written by 'run'")
    ex.add_argument("--every", type=_positive_count, default=1, metavar="K",
                    help="every K-th saved frame, and the last (default 1: all)")
    ex.add_argument("--no-progress", action="store_true", help="no progress bar")
    ex.set_defaults(func=cmd_export)
    cp = sub.add_parser("compare", help="several runs side by side: a table of the "
                                        "parameters they differ in and their figures")
    cp.add_argument("run_dirs", nargs="+", type=_out_path, metavar="RUN_DIR",
                    help="folders written by 'run', two or more")
    cp.add_argument("--out", required=True, type=_out_path, metavar="DIR",
                    help="where compare.md, .csv and .png go (earlier ones replaced)")
    cp.set_defaults(func=cmd_compare)
    va = sub.add_parser("validate", help="run the presets against literature bands")
    va.add_argument("--out", default="runs/validation", type=_out_path, metavar="DIR",
                    help="output folder (default runs/validation); one that holds an "
                         "earlier validation is refused unless --overwrite")
    va.add_argument("--overwrite", action="store_true",
                    help="replace the earlier validation in --out")
    va.add_argument("--presets", nargs="+", metavar="NAME",
                    help="only these presets, each once (default: all)")
    va.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE",
                    help="change one parameter of every preset (as run's --set), e.g. "
                         "--set solver.dt=2.5e-3 to see the validation hold at half the "
                         "step; repeatable; said in validation.md and .csv")
    va.add_argument("--mesh", metavar="FILE",
                    help="mesh bundle (.npz) or surface file (default: the "
                         "embedded procedural mesh)")
    va.add_argument("--breaths", type=_positive_count, default=2, metavar="N",
                    help="breaths per preset (default 2)")
    va.add_argument("--arch", choices=ARCHES, default="auto")
    va.set_defaults(func=cmd_validate)
    g = sub.add_parser("gui", help="open the interactive window")
    g.add_argument("--preset", default="quiet_breathing", metavar="NAME|FILE",
                   help="preset name or YAML file (default quiet_breathing)")
    g.add_argument("--set", action="append", dest="overrides", metavar="KEY=VALUE",
                   help=SET_HELP)
    g.add_argument("--mesh", metavar="FILE", help="mesh bundle (.npz) or surface file")
    g.add_argument("--arch", choices=ARCHES, default="auto")
    g.add_argument("--res", type=_window_size, default=(1280, 800), metavar="WxH",
                   help="window size in pixels (default 1280x800)")
    g.add_argument("--steps-per-frame", type=_positive_count, default=8, metavar="N",
                   help="physics steps per displayed frame (default 8)")
    g.add_argument("--save-dir", default=".", metavar="DIR",
                   help="where presets, screenshots and recordings are saved")
    g.add_argument("--script", metavar="FILE",
                   help="YAML list of timed parameter changes and screenshots")
    g.add_argument("--frames", type=_positive_count, metavar="N",
                   help="close after this many frames")
    g.add_argument("--max-fps", type=_positive_count, metavar="N",
                   help="draw at most N frames a second, and so step the physics at most "
                        "N x --steps-per-frame times a second (default: as fast as it "
                        "goes); spares a shared machine, and paces scripted sessions")
    g.add_argument("--dump", metavar="FILE",
                   help="write the final parameters and metrics to this YAML file")
    g.add_argument("--bones", metavar="DIR", help="folder of bone meshes shown as context")
    g.add_argument("--lungs", metavar="FILE", help="lung mesh shown as context")
    g.set_defaults(func=cmd_gui)
    m = sub.add_parser("mesh", help="prepare and inspect diaphragm meshes")
    msub = m.add_subparsers(dest="mesh_command", required=True)
    p = msub.add_parser("prepare", help="clean, remesh, split, link and label a surface "
                        "(e.g. BodyParts3D) into a simulation bundle")
    p.add_argument("input", metavar="INPUT", help="surface file (PLY, OBJ, STL, OFF, GLB)")
    p.add_argument("--bones", metavar="DIR",
                   help="folder with ribNN_S.ply, costal_cartilage07_S.ply, "
                        "xiphoid.ply: attachments from bone proximity")
    p.add_argument("--lungs", metavar="FILE",
                   help="lung surface: the loaded area is what lies under it")
    p.add_argument("--target-edge", type=_remesh_edge, default=6.0, metavar="MM",
                   help="remeshing edge length in mm (default 6; 0 = no remeshing)")
    p.add_argument("--out", required=True, metavar="BUNDLE.npz", help="bundle to write (.npz)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the bundle at --out (refused otherwise)")
    p.set_defaults(func=cmd_mesh_prepare)
    s_ = msub.add_parser("show", help="render a bundle coloured by region (anterior, "
                         "superior, lateral) into one PNG")
    s_.add_argument("bundle", metavar="BUNDLE", help="mesh bundle (.npz) or surface file")
    s_.add_argument("--out", metavar="PNG", help="PNG to write (default: next to the bundle)")
    s_.add_argument("--bones", metavar="DIR", help="folder of bone meshes drawn as context")
    s_.add_argument("--lungs", metavar="FILE", help="lung surface drawn as context")
    s_.add_argument("--size", type=_view_size, default=VIEW_SIZE, metavar="PX",
                    help="pixels per view, 64-4096 (default 480)")
    s_.set_defaults(func=cmd_mesh_show)
    return ap


def main(argv=None) -> int:
    # Taichi prints its version banner to stdout on import, in the middle of what a
    # script reads (`for p in $(taichi-diaphragm presets | cut -d' ' -f1)`); the
    # backend line names the version instead (backend.init_backend)
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    ends_process = argv is None   # the command line's own process (not a caller's)
    argv = sys.argv[1:] if argv is None else [str(a) for a in argv]
    args = build_parser().parse_args(argv)
    args.argv = argv  # as given, for the run's status.yaml
    args.ends_process = ends_process
    try:
        return args.func(args)
    except KeyboardInterrupt:
        # Ctrl-C before a command has taken over the signals (loading the modules or
        # the mesh, compiling), when nothing has been written yet
        print("taichi-diaphragm: interrupted by the user (Ctrl-C)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:   # an OSError too: before the clause below
        # what reads the output has gone (`taichi-diaphragm presets | head -3`): stop
        # quietly, as a tool killed by SIGPIPE would; the interpreter's last flush of
        # stdout must not fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        if exc.errno != errno.ENAMETOOLONG:
            raise
        # a path checked before anything is written (--out, a run folder, a mesh)
        where = f"{exc.filename}: " if exc.filename else ""
        return _fail(f"{where}a name in the path is too long for the file system (most "
                     "allow 255 bytes a name); choose a shorter one")


if __name__ == "__main__":
    sys.exit(main())
