"""The ``render`` and ``batch`` subcommands of the headless command line (``rendering.cli``):
they build scenes, so they need bpy, which the other subcommands do not."""

import sys
import time
from pathlib import Path

import numpy as np

import bpy

from ..nimble_addon import capture as cap
from ..nimble_addon import dataset as ds
from ..nimble_addon.capture import capture_summary
from ..nimble_addon import ground_truth as gt
from ..nimble_addon import hdri
from ..nimble_addon.dataset import sequences as seq
from ..nimble_addon.dataset.command_line import PROG, CliError, hand_parameters, pose_preset
from ..nimble_addon.dataset.selection import selected_indices
from ..nimble_addon.distributed import workers as dworkers
from . import camera as rcam
from . import capture_post
from . import devices
from . import presets as rpresets
from . import workers as rworkers
from . import world as rworld
from . import wrinkle_bake
from . import wrinkles as rwrinkles
from .batch import _save_png, clear_scene, run_batch, validate
from .material import pack_skin_images
from .scene import HandScene, load_model_for


def _ensure_registered():
    """Register the add-on's classes (property groups the rig needs) when it is not
    enabled, e.g. when running on the bpy module."""
    if hasattr(bpy.types.Object, "nimble"):
        return
    root = sys.modules.get(__package__.rpartition(".")[0])
    if root is not None and hasattr(root, "register"):
        try:
            root.register()
        except Exception as exc:  # noqa: BLE001 - the mesh builder still works
            print(f"{PROG}: note: could not register the add-on ({exc}); using plain meshes",
                  file=sys.stderr)


def _render_inputs(a):
    """Check every render flag (and the --params file) before anything is built or written
    -> (RenderFlags, SampleParams, model). Raises CliError / JobError."""
    values = {k: v for k, v in vars(a).items() if k != "command"}
    f = ds.parse_render_flags(values)
    params = ds.load_params(f.params) if f.params else ds.SampleParams()
    out = Path(f.out)
    if out.is_dir():
        raise CliError(f"--out {out}: is a folder")
    ds.check_output_dir(out.parent)
    if f.blend is not None:
        if Path(f.blend).is_dir():
            raise CliError(f"--blend {f.blend}: is a folder")
        ds.check_output_dir(Path(f.blend).parent)
    try:
        rpresets.load_preset(f.preset)
        hdri.hdri_path(f.hdri)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        model = load_model_for(f.model)
    except (FileNotFoundError, ValueError, OSError) as exc:
        raise CliError(f"--model: {exc}") from None
    return f, params, model


def cmd_render(a):
    f, params, model = _render_inputs(a)
    pose_aa = pose_preset(f, model)
    out = Path(f.out)
    builder = f.builder or "auto"

    try:
        backend = devices.resolve(f.device)
    except devices.DeviceError as exc:
        raise CliError(str(exc)) from None
    if builder != "mesh":
        _ensure_registered()
    scene = bpy.context.scene
    clear_scene(scene)
    rpresets.apply_preset(scene, f.preset, resolution=f.resolution, samples=f.samples)
    devices.apply(scene, backend)
    tissues = f.tissues or (("skin",) if f.view == "skin" and not f.wrinkles else ds.TISSUES)
    hand = HandScene(scene, model_path=f.model, tissues=tissues, builder=builder, model=model,
                     side=f.side or params.side or "right", forearm_mm=f.forearm_mm)
    hand.set_params(**hand_parameters(f, params),
                    pose_aa=pose_aa)
    if f.wrinkles:
        if hand.builder != "rig":
            raise CliError("--wrinkles: the rig is not available (the add-on could not be "
                           "registered)")
        rwrinkles.enable_with_collision(hand.armature)  # baked below, before the render
    hand.set_view(f.view)
    capture = _draw_capture(f)
    c = capture or {}
    rworld.setup_world(scene, f.hdri, f.hdri_rotation, f.hdri_strength,
                       white_balance=c.get("white_balance", 0.0),
                       gain_error=c.get("white_balance_error"))
    rng = np.random.default_rng(f.seed) if f.seed is not None else None
    az, el = f.azimuth, f.elevation
    if rng is None and (az is None or el is None):
        az = -70.0 if az is None else az
        el = 35.0 if el is None else el
    rcam.frame_hand(scene, hand.skin_points_world(), azimuth=az, elevation=el,
                    roll_deg=f.roll, focal_mm=f.focal_mm, margin=f.margin, rng=rng)
    if capture is not None:
        pts = hand.skin_points_world()
        rcam.set_depth_of_field(scene, c.get("dof"), 0.5 * (pts.min(axis=0) + pts.max(axis=0)))
        moving = [hand.armature] if hand.armature is not None else list(hand.meshes.values())
        rcam.set_motion_blur(scene, moving, c.get("motion_blur"),
                             float(np.linalg.norm(np.ptp(pts, axis=0))))
    t0 = time.perf_counter()
    baked = wrinkle_bake.bake_before_render(scene)  # no-op unless a hand has wrinkles on
    if baked:
        print(f"{PROG}: simulated the wrinkles of {len(baked)} hand(s) "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    t0 = time.perf_counter()
    bpy.ops.render.render()
    dt = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    if c.get("noise") or c.get("jpeg_quality"):
        ds.atomic_write_with(out, lambda p: capture_post.save(scene, p, c, _save_png))
    else:
        ds.atomic_write_with(out, lambda p: _save_png(scene, p))
    print(f"{PROG}: wrote {out} ({scene.render.resolution_x}x{scene.render.resolution_y}, "
          f"{scene.cycles.samples} samples, {dt:.1f} s, builder {hand.builder})"
          + (f"; capture {capture_summary(c)}" if capture is not None else ""), flush=True)
    if f.annotate:
        _write_annotation(f, scene, hand, out, pose_aa, az, el, capture)
    if f.blend:
        pack_skin_images(hand.skin_material)
        bpy.ops.wm.save_as_mainfile(filepath=str(Path(f.blend).resolve()), copy=True)
    return 0


def _draw_capture(f):
    """The camera effects of ``render --capture`` (the batch's draw: defaults < the preset's
    capture < the flag's table, from the stream [seed, 1]), or None without the flag."""
    if f.capture is None:
        return None
    data = rpresets.load_preset(f.preset)
    table = {**cap.CAPTURE_DEFAULTS, **(ds.parse_preset(data, where=data["name"]).capture or {}),
             **f.capture}
    return cap.draw_capture(np.random.default_rng([f.seed or 0, 1]), table)


def _write_annotation(f, scene, hand, out, pose_aa, az, el, capture=None):
    K, w2c = rcam.camera_matrices(scene)
    s = {"id": out.stem, "index": 0, "seed": f.seed, "theta": hand.theta, "beta": hand.beta,
         "alpha": hand.alpha, "root_rotation": hand.root_rotation,
         "hdri": f.hdri, "hdri_rotation": f.hdri_rotation, "hdri_strength": f.hdri_strength,
         "light": None, "capture": capture,
         "camera": {"azimuth": az, "elevation": el, "roll": f.roll, "focal_mm": f.focal_mm,
                    "margin": f.margin}}
    size = (scene.render.resolution_x, scene.render.resolution_y)

    (first,), _ = gt.annotate_hands(hand.model, [(hand.output, hand.matrix_world())], K, w2c,
                                    size)
    extra = {"preset": f.preset, **ds.first_hand_keys(first), "hands": [first]}
    if pose_aa is not None:
        extra.update(pose_preset=f.pose, theta=None, pose_aa=hand._pose_aa_with_root())
    ann = ds.annotation(s, hand.joints_world(), K, w2c, size, extra=extra)
    ann["files"] = {out.name: ds.file_record(out)}
    ds.atomic_write_json(out.with_suffix(".json"), ann)


def cmd_batch_workers(a):
    """--workers N / --gpus: check everything here, then run one process per worker."""
    if a.force:
        raise CliError("--force with --workers/--gpus: every worker would re-render every "
                       "sample; run one process with --force")
    if a.dry_run:
        raise CliError("--dry-run with --workers/--gpus: run the dry run in one process")
    job, shard, _ = validate(a.job, a.out, a.shard, model=a.model, device=a.device)
    ids = seq.unit_ids(job, selected_indices(job, shard, a.only))
    before = dworkers.complete_on_disk(a.out, job.digest(), ids)
    try:
        if a.gpus:
            backend = devices.resolve(job.device)
            gpus = devices.gpu_ids(a.gpus, backend)
            envs = dworkers.worker_environments(backend=backend, gpus=gpus)
            argv = dworkers.worker_argv(a, shard, backend, a.threads)
        else:
            backend = devices.resolve(job.device)
            envs = dworkers.worker_environments(n_workers=a.workers)
            threads = a.threads or (dworkers.cpu_threads(a.workers) if backend == "cpu" else 0)
            argv = dworkers.worker_argv(a, shard, backend, threads)
    except devices.DeviceError as exc:
        raise CliError(str(exc)) from None
    codes = rworkers.run_workers(argv, envs)
    print(f"{PROG}: {len(codes)} worker(s) finished, exit codes {codes}", flush=True)
    after = dworkers.complete_on_disk(a.out, job.digest(), ids)
    print(f"{PROG}: {dworkers.workers_report(ids, before, after)}", flush=True)
    return max(codes) if codes else 0


def cmd_batch(a):
    if a.workers < 1 or a.workers > 1024:
        raise CliError(f"--workers: expected 1..1024, got {a.workers}")
    if a.threads < 0 or a.threads > 4096:
        raise CliError(f"--threads: expected 0..4096, got {a.threads}")
    if a.gpus and a.workers > 1:
        raise CliError("--gpus and --workers: give one (--gpus starts one worker per GPU)")
    if a.builder != "mesh":  # the rig (asked for, or for a job with wrinkles) needs it
        _ensure_registered()
    if a.workers > 1 or a.gpus:
        return cmd_batch_workers(a)
    stats = run_batch(a.job, a.out, shard=a.shard, only=a.only, force=a.force,
                      builder=a.builder, dry_run=a.dry_run, model=a.model, device=a.device,
                      threads=a.threads, write_manifests=not a.no_manifest)
    return 1 if stats.get("failed") else 0


