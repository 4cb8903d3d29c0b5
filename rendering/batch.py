"""The batch renderer: a job (``nimble_addon.dataset.Job``) -> per-sample PNG (+ EXR passes)
and annotation JSON, a manifest per job (per shard), resumable and atomic.

Order of writes per sample: PNG, EXR (if passes), then the JSON, which records every file's
size: a sample is complete exactly when its JSON parses and the files match it
(``dataset.sample_complete``), so a crash at any point leaves an incomplete sample that the
next run redoes.
"""

import json
import platform
import time
from pathlib import Path

import numpy as np

import bpy

from ..nimble_addon import ModelNotFoundError
from ..nimble_addon import backgrounds as nbg
from ..nimble_addon import dataset as ds
from ..nimble_addon import exr_passes
from ..nimble_addon import ground_truth as gt
from ..nimble_addon import pass_index as pidx
from ..nimble_addon.dataset import sequences as seq
from ..nimble_addon.dataset.selection import selected_indices, units_to_render
from ..nimble_addon.distributed import claims as dclaims
from ..nimble_addon.distributed import workers as dworkers
from ..nimble_addon.png_io import png_bytes
from ..nimble_addon.pose_limits import PoseSource
from . import camera as rcam
from . import capture_post
from . import devices as rdevices
from . import exposure as rexp
from . import hair as rhair
from . import occluders as rocc
from . import presets as rpresets
from . import wrinkle_bake
from . import world as rworld
from . import wrinkles as rwrinkles
from .scene import LIGHT_NAME, HandScene, load_model_for, set_extra_light


def validate(job_path, out_dir, shard="0/1", model=None, device=None):
    """Everything that can be checked before writing: job, shard, output folder, preset,
    model (``model``: a path that replaces the job's; ``device``: a device that replaces
    the job's). Returns (job, shard tuple, model). Raises ds.JobError with a message naming
    the problem."""
    shard_t = ds.parse_shard(shard)
    # HDRI names are checked here: the job's own folders add to them.
    job = ds.load_job(job_path, presets=rpresets.preset_names())
    if model is not None:
        job = ds.parse_job(dict(job.to_dict(), model=model), source=f"{job.source} (--model)",
                           presets=rpresets.preset_names())
    if device is not None:
        job = ds.parse_job(dict(job.to_dict(), device=device),
                           source=f"{job.source} (--device)", presets=rpresets.preset_names())
    rpresets.load_preset(job.preset)
    try:
        names = rworld.hdri_names(hdri_dirs(job))
    except rworld.HdriError as exc:
        raise ds.JobError(f"{job.source}: 'hdri_dirs': {exc}") from None
    if job.hdris != "all":
        bad = [h for h in job.hdris if h not in names]
        if bad:
            raise ds.JobError(f"{job.source}: 'hdris': unknown HDRI(s) {bad}; available: "
                              f"{names}")
    if not names:
        raise ds.JobError("no HDRI is installed in hdri/ or in the job's 'hdri_dirs'")
    seq.n_frames(job)  # a sequence's pose file is read (and checked) before anything is written
    effective_capture(job)
    try:
        if job.backgrounds and not rworld.backdrop_images(job.backgrounds):
            raise ds.JobError(f"{job.source}: 'backgrounds': no images in "
                              f"{list(job.backgrounds)}")
    except rworld.HdriError as exc:
        raise ds.JobError(f"{job.source}: 'backgrounds': {exc}") from None
    ds.check_output_dir(out_dir)
    if Path(out_dir).is_dir():
        ds.check_manifest_compatible(out_dir, job)
    try:
        model = load_model_for(job.model)
    except (ModelNotFoundError, ValueError, OSError) as exc:
        raise ds.JobError(f"{job.source}: 'model': {exc}") from None
    return job, shard_t, model


def hdri_dirs(job):
    """The job's HDRI folders, then the one set in the preferences."""
    return list(job.hdri_dirs) + [d for d in rworld.preference_dirs() if d not in job.hdri_dirs]


def effective_capture(job):
    """The capture table: defaults < the preset's ``capture`` < the job's."""
    data = rpresets.load_preset(job.preset)
    return job.capture_settings(ds.parse_preset(data, where=data["name"]).capture)


def clear_scene(scene):
    for obj in list(scene.objects):
        bpy.data.objects.remove(obj)


def configure_passes(scene, passes):
    vl = scene.view_layers[0]
    vl.use_pass_z = "depth" in passes
    vl.use_pass_normal = "normal" in passes
    vl.use_pass_object_index = "tissue_index" in passes
    vl.use_pass_material_index = "bone_index" in passes


def _save_png(scene, path):
    s = scene.render.image_settings
    if hasattr(s, "media_type"):
        s.media_type = "IMAGE"
    s.file_format = "PNG"
    s.color_mode = "RGB"
    s.color_depth = "8"
    s.compression = 15
    bpy.data.images["Render Result"].save_render(filepath=str(path), scene=scene)


class BatchRenderer:
    """Holds the scene for a job; ``render_sample(index)`` renders and writes one sample."""

    def __init__(self, job, model, out_dir, builder="mesh", log=print, device="cpu",
                 threads=0):
        self.job = job
        self.out = Path(out_dir)
        self.log = log
        self.scene = bpy.context.scene
        self.key = (job.digest(), builder, device, threads, id(model))
        clear_scene(self.scene)
        t0 = time.perf_counter()
        preset = rpresets.apply_preset(self.scene, job.preset, resolution=job.resolution,
                                       samples=job.cycles_samples)
        self.preset = preset["name"]
        rdevices.apply(self.scene, device)
        self.device = device
        if threads:
            self.scene.render.threads_mode = "FIXED"
            self.scene.render.threads = int(threads)
        configure_passes(self.scene, job.exr_passes())
        self.hdri_dirs = hdri_dirs(job)
        self.hdri_kinds = rworld.hdri_kinds(self.hdri_dirs)
        self.hdri_names = sorted(self.hdri_kinds)
        self.capture = effective_capture(job)
        self.backgrounds = rworld.backdrop_images(job.backgrounds)
        self.photos = nbg.shipped()
        self.photo_info = nbg.catalogue()
        self.poses = PoseSource(model, job.pose_source, job.pose_noise, job.pose_file or None,
                                job.pose_check)
        if self.poses.unchecked_reason:
            log(f"nimble batch: note: {self.poses.unchecked_reason}")
        self.model = model
        self.hands = [self._new_hand(k, builder) for k in range(job.hands)]
        self.hand = self.hands[0]
        rcam.ensure_camera(self.scene)
        self.setup_seconds = time.perf_counter() - t0

    def _new_hand(self, k, builder):
        """Hand k of the image; its objects carry hand k's pass indices (``pass_index``)."""
        job = self.job
        hand = HandScene(self.scene, model_path=job.model, tissues=job.needed_tissues(),
                         builder=builder, model=self.model, collision=job.collision,
                         name="NIMBLE Hand" if k == 0 else f"NIMBLE Hand {k + 1}",
                         forearm_mm=job.forearm_mm)
        if job.collision and hand.builder == "rig":
            hand.armature.nimble.use_collision = True
        if job.wrinkles:
            if hand.builder != "rig":
                raise RuntimeError("'wrinkles' needs the rig builder (the cloth runs on the "
                                   "rigged skin): run with --builder rig or auto")
            rwrinkles.enable_with_collision(hand.armature)  # baked before each render
        for tissue, obj in hand.meshes.items():
            obj.pass_index = pidx.object_index(k, tissue)
        if job.hair and "skin" in hand.meshes:
            rhair.add_hair(hand.meshes["skin"], self.model, hand.alpha)
        if hand.forearm is not None:
            hand.forearm.obj.pass_index = pidx.object_index(k, "forearm")
        hand.set_view(job.view)
        return hand

    def alive(self):
        """Whether this renderer's scene and objects still exist (for reuse between runs)."""
        try:
            return self.scene == bpy.context.scene and all(
                o.name in self.scene.objects for h in self.hands for o in h.meshes.values())
        except ReferenceError:
            return False

    _trajectories = (None, None)

    def trajectories(self, s):
        """Per hand (frames, 20, 3) pose axis-angles of sequence sample ``s`` (cached)."""
        if self._trajectories[0] != s["index"]:
            self._trajectories = (s["index"], [
                seq.trajectory_pose_aa(self.job, self.model, s, k, h)
                for k, h in enumerate(s["hands"])])
        return self._trajectories[1]

    def _sequence_points(self, s):
        """World skin points of every hand over all frames (the camera frames them all)."""
        pts = []
        for hand, h, poses in zip(self.hands, s["hands"], self.trajectories(s)):
            out = self.model.forward(pose_aa=poses, beta=h["beta"], side=h["side"])
            surf = np.asarray(self.model.skin_v_surface_mask, dtype=bool)
            m2w = gt.model_to_world(hand.matrix_world())
            pts.append(gt.transform(out.skin_v[:, surf].reshape(-1, 3), m2w))
        return np.concatenate(pts)

    def _sequence_start_joints(self, s):
        """World joints (25, 3) of the first hand at frame 0 (one camera per sequence)."""
        h = s["hands"][0]
        out = self.model.forward(pose_aa=self.trajectories(s)[0][0], beta=h["beta"],
                                 side=h["side"])
        return gt.transform(out.joints[0], gt.model_to_world(self.hand.matrix_world()))

    def _pose_hands(self, s, frame=None):
        """Side, parameters and place of every hand of sample ``s`` (at ``frame`` of a
        sequence)."""
        poses = self.trajectories(s) if frame is not None else [None] * len(self.hands)
        for hand, h, traj in zip(self.hands, s["hands"], poses):
            was = hand.side
            hand.set_side(h["side"])
            if hand.side != was and hand.builder == "rig":
                for tissue, obj in hand.meshes.items():  # a new armature and meshes
                    obj.pass_index = pidx.object_index(self.hands.index(hand), tissue)
                if self.job.wrinkles:
                    rwrinkles.enable_with_collision(hand.armature)
            if traj is None:
                hand.set_params(theta=h["theta"], beta=h["beta"], alpha=h["alpha"],
                                root_rotation=h["root_rotation"], pose_aa=h.get("pose_aa"))
            else:
                hand.set_params(pose_aa=traj[frame], beta=h["beta"], alpha=h["alpha"],
                                root_rotation=h["root_rotation"])
            hand.set_offset(h["offset"])
            if self.job.hair and "skin" in hand.meshes:
                if not rhair.has_hair(hand.meshes["skin"]):  # a new rig for the other side
                    rhair.add_hair(hand.meshes["skin"], self.model, hand.alpha)
                rhair.set_hair_alpha(hand.meshes["skin"], self.model, hand.alpha)

    def render_sample(self, index, frame=None, claim=None):
        """Render sample ``index`` (``frame`` of it for a sequence); returns (total seconds,
        Cycles seconds). On any failure the sample's temporaries are removed (its finished
        files stay: without the JSON, written last, the sample is incomplete and the next run
        redoes it). With a ``claim`` (nimble_addon.distributed.claims.Claim) it is renewed
        before rendering, and the annotation is written only while it is held (else
        ClaimLost)."""
        sid = ds.sample_id(self.job, index)
        if frame is not None:
            sid = seq.frame_id(sid, frame)
        self._claim = claim
        try:
            return (self._render_sample(index) if frame is None
                    else self._render_sample(index, frame))
        except BaseException:
            ds.remove_stale_temps(self.out, sid)
            raise
        finally:
            self._claim = None

    _claim = None

    def _render_sample(self, index, frame=None):
        claim = self._claim
        t0 = time.perf_counter()
        job, scene = self.job, self.scene
        s, sample_id = self._draw(index, frame)
        sid = s["id"]
        cap = s["capture"] or {}
        pts, cam_origin, occ_objs = self._stage(s, frame, cap)
        t_render = time.perf_counter()
        exposure, occ_objs = self._meter(s, sid, occ_objs)
        meter_s = time.perf_counter() - t_render
        self._set_background(s, exposure, cap, pts)
        passes = job.exr_passes()
        exr_tmp, render_s = self._render(sid, passes, exposure, claim)
        render_s += meter_s
        K, w2c = rcam.camera_matrices(scene)
        r = scene.render
        size = (int(r.resolution_x * r.resolution_percentage / 100),
                int(r.resolution_y * r.resolution_percentage / 100))
        files = self._write_images(sid, cap, passes, exr_tmp, size)
        records, hand_png = self._hand_records(s, frame, (K, w2c, size), files)
        for rec in records:  # keypoints behind an occluder are hidden (COCO 1)
            hidden = rocc.blocked(occ_objs, cam_origin, rec["keypoints_3d"])
            rec["keypoints_visibility"] = [1 if b and v == 2 else v for v, b in
                                           zip(rec["keypoints_visibility"], hidden)]
        first = records[0]
        kp3 = np.asarray(first["keypoints_3d"])
        vis, d_surf = self.hand.keypoint_visibility(cam_origin, kp3)
        vis = vis & ~rocc.blocked(occ_objs, cam_origin, kp3)
        s["exposure"] = exposure
        ann = ds.annotation(s, self.hand.joints_world(), K, w2c, size, extra={
            # the first hand's keypoints at the top level, in the dataset convention; every
            # hand (with its own side, boxes, poses, ...) in "hands"
            **ds.first_hand_keys(first),
            "hands": records,
            "hand_mask": {"file": hand_png.name,
                          "values": "0 = no hand, k + 1 = hand k (front-most)"},
            "ground_truth_version": gt.GROUND_TRUTH_VERSION,
            "sequence": None if frame is None else {
                "sample_id": sample_id, "frame": int(frame), "frames": seq.n_frames(job),
                "trajectory": "pose_file" if job.pose_file else job.trajectory},
            "keypoints_visible": vis.tolist(),
            "keypoints_surface_distance": d_surf.round(6).tolist(),
            "preset": self.preset,
            "cycles_samples": int(scene.cycles.samples),
            "view": job.view,
            "passes": {
                "file": f"{sid}.exr" if passes else None,
                "layers": passes,
                "masks_file": f"{sid}.masks.exr" if "amodal" in job.passes else None,
                **pidx.describe(with_forearm=self.hand.forearm is not None),
            },
            "job_digest": job.digest(),
            "render_seconds": round(render_s, 4),
        })
        ann["files"] = files
        if claim is not None and not claim.held():
            raise ClaimLost(sid)  # another worker took it over: its copy is the one kept
        ds.atomic_write_json(self.out / f"{sid}.json", ann)
        return time.perf_counter() - t0, render_s + self._amodal_seconds

    def _draw(self, index, frame):
        """The sample (a frame's, with its own id) drawn and its hands posed ->
        (sample, the sample's id)."""
        s = ds.draw_sample(self.job, index, self.hdri_names, self.hdri_kinds, self.poses,
                           self.capture, (len(self.photos), len(self.backgrounds)))
        sample_id = s["id"]
        if frame is not None:
            s = dict(s, id=seq.frame_id(sample_id, frame))
        self._pose_hands(s, frame)
        if self.job.view == "cutaway":
            for hand in self.hands:
                hand.set_view("cutaway")
        return s, sample_id

    def _stage(self, s, frame, cap):
        """World, extra light, camera, occluders, depth of field, motion blur and seed of
        sample ``s`` -> (hand skin points (N, 3), camera origin (3,), occluder objects)."""
        job, scene = self.job, self.scene
        rworld.setup_world(scene, s["hdri"], s["hdri_rotation"], s["hdri_strength"],
                           white_balance=cap.get("white_balance", 0.0),
                           gain_error=cap.get("white_balance_error"), dirs=self.hdri_dirs)
        # The exposure pre-pass sees the map behind the hand, never the last sample's photo
        # (its edge pixels would otherwise depend on the order the samples are rendered in).
        rworld.set_backdrop(scene, None)
        pts = (np.concatenate([hand.skin_points_world() for hand in self.hands])
               if frame is None else self._sequence_points(s))
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        set_extra_light(scene, s["light"], target=centre)
        c = s["camera"]
        direction = ds.clear_of_forearm(ds.direction_from_angles(c["azimuth"], c["elevation"]),
                                        self.hand.joints_world() if frame is None
                                        else self._sequence_start_joints(s),
                                        job.forearm_clearance_deg)
        rcam.frame_hand(scene, pts, direction=direction, roll_deg=c["roll"],
                        focal_mm=c["focal_mm"], margin=c["margin"])
        cam_origin = np.array(scene.camera.matrix_world)[:3, 3]
        kp3 = self.hand.joints_world()[list(ds.KEYPOINT21_FROM_JOINT25)]
        occ_objs = rocc.place(scene, s["occluders"], kp3, cam_origin, pts)
        rcam.set_depth_of_field(scene, cap.get("dof"), centre)
        moving = [o for h in self.hands
                  for o in ([h.armature] if h.armature is not None else h.meshes.values())]
        rcam.set_motion_blur(scene, moving, cap.get("motion_blur"),
                             float(np.linalg.norm(np.ptp(pts, axis=0))))
        scene.cycles.seed = s["seed"] % (2 ** 31)
        return pts, cam_origin, occ_objs

    def _meter(self, s, sid, occ_objs):
        """Exposure metering (when the sample has it) -> (exposure record or None, the
        occluders kept: those hiding too much of the hand are removed)."""
        if s["exposure"] is None:
            return None, occ_objs
        exposure, kept = rexp.meter(self.scene, self.out / f"{sid}.exposure.exr",
                                    s["exposure"], self.job.exposure_settings(), LIGHT_NAME,
                                    occ_objs)
        if len(kept) < len(occ_objs):  # they hid too much of the hand
            s["occluders"] = s["occluders"][:len(kept)]
            for o in occ_objs[len(kept):]:
                bpy.data.objects.remove(o)
        return exposure, kept

    def _set_background(self, s, exposure, cap, pts):
        """Show the sample's background (``backgrounds.draw_background``; None = the HDRI)
        behind the hand: cropped to the frame, defocused as the camera would (its f-stop, or
        NO_DOF_F_STOP without depth of field, the background ``distance_ratio`` × the hand's
        distance away), with the camera's white-balance error, and as bright as
        ``luminance_ratio`` × the hand's metered luminance; its annotation goes into
        ``s["background"]``. pts (N, 3): the hands' skin points (their centre is focused)."""
        scene, bg = self.scene, s["background"]
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        if bg is None:
            rworld.set_backdrop(scene, None)
            s["background"] = {"kind": "hdri"}
            return
        if bg["kind"] == "photo":
            name, path = self.photos[bg["image"]]
            info = self.photo_info[name]
            record = {"kind": "photo", "name": name, "file": f"backgrounds/{info['file']}",
                      "author": info["author"], "licence": info["licence"],
                      "source": info["source"]}
        else:
            path = self.backgrounds[bg["image"]]
            record = {"kind": "user", "file": str(path)}
        r = scene.render
        size = (int(r.resolution_x * r.resolution_percentage / 100),
                int(r.resolution_y * r.resolution_percentage / 100))
        cam = scene.camera
        m = np.array(cam.matrix_world)
        focus = float(max((np.asarray(centre) - m[:3, 3]) @ -m[:3, 2], 1e-3))
        f_stop = cap["dof"]["f_stop"] if cap.get("dof") else nbg.NO_DOF_F_STOP
        sensor_px = size[1] if cam.data.sensor_fit == "VERTICAL" else (
            size[0] if cam.data.sensor_fit == "HORIZONTAL" else max(size))
        sigma = nbg.defocus_sigma_px(cam.data.lens, f_stop, focus, bg["distance_ratio"],
                                     cam.data.sensor_width, sensor_px)
        reference = (exposure["target"] if exposure and exposure.get("metered")
                     else nbg.REFERENCE_LUMINANCE)
        rgb, info = nbg.compose(rworld.linear_pixels(path), size, bg, reference, sigma,
                                cap.get("white_balance_error"))
        rworld.set_backdrop(scene, rgb)
        s["background"] = {**record, "zoom": bg["zoom"], "centre": bg["centre"],
                           "luminance_ratio": bg["luminance_ratio"],
                           "distance_ratio": bg["distance_ratio"], "focus_m": round(focus, 4),
                           "f_stop": round(float(f_stop), 3), **info}

    def _render(self, sid, passes, exposure, claim):
        """Render the sample (wrinkles baked first); the hand's luminance goes into
        ``exposure``. Returns (the EXR written, or None, render seconds)."""
        scene = self.scene
        exr_tmp = None
        # The EXR holds every enabled pass (Blender writes it while rendering); with exposure
        # metering it is always written (Combined + Object Index) to measure the hand.
        measure = exposure is not None
        if measure:
            scene.view_layers[0].use_pass_object_index = True
        if passes or measure:
            exr_tmp = ds.temp_path(self.out / f"{sid}.exr")
            rexp.use_multilayer_exr(scene)
            scene.render.filepath = str(exr_tmp)
            scene.render.use_file_extension = False
        wrinkle_bake.bake_before_render(scene)  # no-op unless a hand has wrinkles on
        if claim is not None and not claim.renew():
            raise ClaimLost(sid)
        t_final = time.perf_counter()
        try:
            bpy.ops.render.render(write_still=exr_tmp is not None)
        except BaseException:
            if exr_tmp is not None:
                exr_tmp.unlink(missing_ok=True)
            raise
        render_s = time.perf_counter() - t_final
        if measure:
            lum, n_px = rexp.read_hand_luminance(exr_tmp)
            exposure["hand_luminance"] = round(lum, 6)
            exposure["hand_pixels"] = n_px
            if not passes:
                exr_tmp.unlink(missing_ok=True)
            scene.view_layers[0].use_pass_object_index = "tissue_index" in passes
        return exr_tmp, render_s

    def _write_images(self, sid, cap, passes, exr_tmp, size):
        """The PNG (with the capture effects), the EXR passes and the amodal masks ->
        {file name: record}."""
        scene, job = self.scene, self.job
        files = {}
        png = self.out / f"{sid}.png"
        if cap.get("noise") or cap.get("jpeg_quality"):
            ds.atomic_write_with(png, lambda p: capture_post.save(scene, p, cap, _save_png))
        else:
            ds.atomic_write_with(png, lambda p: _save_png(scene, p))
        files[png.name] = ds.file_record(png)
        if passes:
            exr = self.out / f"{sid}.exr"
            if not exr_tmp.is_file() or exr_tmp.stat().st_size == 0:
                raise OSError(f"{exr}: Blender wrote no EXR")
            if bpy.app.version < (5, 0, 0):  # Blender 4.x: the same layout as 5.x
                exr_passes.to_pass_parts(exr_tmp)
            ds.finish_temp(exr_tmp, exr)
            files[exr.name] = ds.file_record(exr)
        if "amodal" in job.passes:
            masks = self.out / f"{sid}.masks.exr"
            ds.atomic_write_with(masks, lambda p: self._write_amodal(p, size, sid))
            files[masks.name] = ds.file_record(masks)
        return files

    def _hand_records(self, s, frame, camera, files):
        """Every hand's ground truth (``gt.annotate_hands``) with its parameters, and the
        hand-id mask written -> (records, mask path). camera: (K, w2c, size)."""
        K, w2c, size = camera
        records, hand_ids = gt.annotate_hands(
            self.model, [(h.output, h.matrix_world()) for h in self.hands], K, w2c, size)
        for rec, h in zip(records, s["hands"]):
            rec.update({k: h[k] for k in ("theta", "beta", "alpha", "root_rotation", "offset",
                                          "person", "pose")})
            if h.get("pose_aa") is not None:
                rec["pose_aa"] = h["pose_aa"]
            rec["object_pass_index"] = pidx.hand_object_indices(rec["hand_index"])
            if frame is not None:
                rec["pose_aa"] = self.trajectories(s)[rec["hand_index"]][frame]
        hand_png = self.out / f"{s['id']}.hands.png"
        ds.atomic_write_bytes(hand_png, png_bytes(hand_ids))
        files[hand_png.name] = ds.file_record(hand_png)
        return records, hand_png

    _amodal_seconds = 0.0

    def _write_amodal(self, path, size, sid):
        """Render each tissue of each hand alone (1 sample, no denoising, no bounces) for its
        index pass and write the masks as one EXR (UINT channels): ``skin`` (0/1),
        ``muscle_group`` (0 = none, 1..7), ``bone_part`` (0 = none, 1..20) for hand 0, and
        ``hand<k>.skin`` etc. for hand k >= 1. Counted as Cycles time."""
        import OpenEXR  # deferred: only EXR passes need it (not in a stock Blender)

        scene, vl = self.scene, self.scene.view_layers[0]
        c = scene.cycles
        saved = {k: getattr(c, k) for k in ("samples", "use_denoising", "max_bounces",
                                             "transparent_max_bounces", "use_adaptive_sampling")}
        saved_vl = {k: getattr(vl, k) for k in ("use_pass_z", "use_pass_normal",
                                               "use_pass_object_index",
                                               "use_pass_material_index")}
        every = [o for h in self.hands for o in h.meshes.values()]
        # the forearms stay hidden: the masks are the hands' tissues alone
        every += [h.forearm.obj for h in self.hands if h.forearm is not None]
        hidden = [o.hide_render for o in every]
        views = [h.skin_material.get("nimble_view", "skin") if h.skin_material is not None
                 else "skin" for h in self.hands]
        w, h = size
        masks = {}
        t0 = time.perf_counter()
        try:
            c.samples, c.use_denoising, c.max_bounces = 1, False, 0
            c.transparent_max_bounces, c.use_adaptive_sampling = 0, False
            vl.use_pass_z = vl.use_pass_normal = vl.use_pass_object_index = False
            vl.use_pass_material_index = True
            for hand, view in zip(self.hands, views):
                if view != "skin":
                    hand.set_view("skin")
            rexp.use_multilayer_exr(scene)
            scene.render.use_file_extension = False
            for k, hand in enumerate(self.hands):
                layer = f"hand{k}." if k else ""
                for name in ("skin", "muscle_group", "bone_part"):
                    masks[layer + name] = np.zeros((h, w), np.uint32)
                for tissue, obj in hand.meshes.items():
                    for o in every:
                        o.hide_render = o is not obj
                    tmp = ds.temp_path(self.out / f"{sid}.masks.{tissue}{k or ''}.exr")
                    try:
                        scene.render.filepath = str(tmp)
                        bpy.ops.render.render(write_still=True)
                        if bpy.app.version < (5, 0, 0):
                            exr_passes.to_pass_parts(tmp)
                        with OpenEXR.File(str(tmp), separate_channels=True) as f:
                            part = next(p for p in f.parts
                                        if p.name().endswith("Material Index"))
                            idx = np.rint(next(iter(part.channels.values())).pixels).astype(
                                np.int64)
                    finally:
                        tmp.unlink(missing_ok=True)
                    if tissue == "skin":
                        masks[layer + "skin"] = pidx.skin_material_mask(idx)
                    elif tissue == "muscle":
                        masks[layer + "muscle_group"] = pidx.muscle_group_mask(idx)
                    else:
                        masks[layer + "bone_part"] = pidx.bone_part_mask(idx)
        finally:
            for k, v in saved.items():
                setattr(c, k, v)
            for k, v in saved_vl.items():
                setattr(vl, k, v)
            for o, was in zip(every, hidden):
                o.hide_render = was
            for hand, view in zip(self.hands, views):
                if view != "skin":
                    hand.set_view(view)
        self._amodal_seconds = time.perf_counter() - t0
        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        OpenEXR.File(header, masks).write(str(path))


class ClaimLost(RuntimeError):
    """Another worker took over this sample's claim (after the lease ran out)."""


#: The last BatchRenderer (its scene): a worker process that runs several chunks of one job
#: (the Ray runner) pays the set-up once.
_last_renderer = None


def renderer_for(job, model, out, builder, log, device, threads):
    """A BatchRenderer for this job, reusing the last one when it renders the same job with
    the same settings and its scene is intact."""
    global _last_renderer
    r = _last_renderer
    if r is not None and r.key == (job.digest(), builder, device, threads, id(model)) \
            and r.alive():
        r.out, r.log, r.setup_seconds = Path(out), log, 0.0
        return r
    _last_renderer = None
    _last_renderer = BatchRenderer(job, model, out, builder=builder, log=log, device=device,
                                   threads=threads)
    return _last_renderer


def write_manifest(out, job, shard, ids, stats, status=None, others_running=False):
    """Write this shard's manifest under its own claim (workers share it); the status is
    read from disk unless given ("running" instead of "incomplete" while ``others_running``
    workers hold samples)."""
    with dclaims.claim_blocking(out, ds.manifest_name(shard)):
        dworkers.remove_temps_of(out, Path(ds.manifest_name(shard)).stem)
        status = status or dworkers.status_on_disk(out, job.digest(), ids)
        if status == "incomplete" and others_running:
            status = "running"
        ds.atomic_write_json(out / ds.manifest_name(shard),
                             manifest(job, shard, ids, status, stats))
    return status


def manifest(job, shard, ids, status, stats):
    return {
        "format": "nimble-dataset",
        "annotation_version": ds.ANNOTATION_VERSION,
        "status": status,
        "job": job.to_dict(),
        "job_source": str(job.source),
        "job_digest": job.digest(),
        "shard": list(shard),
        "samples": ids,
        "stats": stats,
        "software": {"blender": bpy.app.version_string, "python": platform.python_version(),
                     "numpy": np.__version__},
        "conventions": {
            "units": "metres, Blender world frame (z up)",
            "camera": "OpenCV: x right, y down, z forward; pixel (0, 0) = centre of the "
                      "top-left pixel",
            "joints_3d": "25 NIMBLE joints", "keypoints": "21 (wrist, thumb CMC..tip, "
                                                        "index..little MCP, PIP, DIP, tip)",
        },
    }


def run_batch(job_path, out_dir, shard="0/1", only=None, force=False, builder=None,
              log=None, dry_run=False, model=None, device=None, threads=0,
              write_manifests=True):
    """Render a job (see docs/RENDERING.md). Returns a stats dict (with ``rendered_ids``).
    Raises ds.JobError for invalid input (before anything is written). ``builder`` None:
    plain meshes, or the rig when the job asks for wrinkles; ``model``: a model path
    replacing the job's; ``device``: a ``devices.DEVICE_CHOICES`` name overriding the job's.
    Each sample is rendered under a claim, so several processes can share one folder;
    ``write_manifests`` False leaves the manifest to the caller (the Ray runner's last
    task)."""
    log = log or (lambda msg: print(msg, flush=True))
    job, shard_t, model = validate(job_path, out_dir, shard, model=model, device=device)
    if builder is None:
        builder = "rig" if job.wrinkles else "mesh"
    if job.wrinkles and builder == "mesh":
        raise ds.JobError("'wrinkles': needs the rig builder (the cloth runs on the rigged "
                          "skin); drop --builder mesh")
    indices = selected_indices(job, shard_t, only)
    n_frames = seq.n_frames(job)

    def unit_ids(i):  # a still's id, or a sequence sample's frame ids
        sid = ds.sample_id(job, i)
        return [sid] if job.kind == "still" else [seq.frame_id(sid, f) for f in range(n_frames)]

    ids = seq.unit_ids(job, indices)
    out = Path(out_dir)
    if dry_run:
        for i in indices:
            s = ds.draw_sample(job, i, rworld.hdri_names(hdri_dirs(job)))
            log(json.dumps(ds.to_jsonable({k: s[k] for k in ("id", "seed", "hdri")})))
        return {"planned": len(indices)}
    try:
        backend = rdevices.resolve(job.device, log=log)
    except rdevices.DeviceError as exc:
        raise ds.JobError(str(exc)) from None
    units = [(i, None if job.kind == "still" else f, uid)
             for i in indices for f, uid in enumerate(unit_ids(i))]
    todo = units_to_render(out, job.digest(), units, force)
    stats = {"planned": len(ids), "skipped": len(ids) - len(todo), "rendered": 0,
             "failed": 0, "held_elsewhere": 0, "setup_seconds": 0.0, "render_seconds": 0.0,
             "wall_seconds": 0.0, "device": backend}
    try:
        out.mkdir(parents=True, exist_ok=True)
        # The samples to render are cleaned under their claims; here the others' leftovers
        # of dead runs on this host (by the writer's pid in the name).
        temps = ds.temp_names(out)
        pending = {uid for _, _, uid in todo}
        for sid in ids:
            if sid not in pending:
                ds.remove_stale_temps(out, sid, temps)
                dclaims.remove_if_stale(out, sid)  # a worker killed after writing it
        if write_manifests:
            write_manifest(out, job, shard_t, ids, stats, status="running")
    except OSError as exc:
        raise ds.OutputError(f"--out {out}: cannot write ({exc.strerror or exc})") from None
    log(f"nimble batch: {len(ids)} sample(s) in shard {shard_t[0]}/{shard_t[1]}, "
        f"{stats['skipped']} already complete, {len(todo)} to render on {backend} -> {out}")
    t_start = time.perf_counter()
    rendered = []
    stopped = _render_all(job, model, out, (builder, log, backend, threads), todo, stats,
                          rendered, force, t_start) if todo else None
    renderer = _last_renderer
    if todo and renderer is not None and renderer.key[0] == job.digest():
        stats["pose_draws"] = renderer.poses.draws
        stats["pose_rejection_rate"] = round(renderer.poses.rejection_rate, 4)
    stats["wall_seconds"] = round(time.perf_counter() - t_start, 4)
    stats["render_seconds"] = round(stats["render_seconds"], 4)
    status = dworkers.status_on_disk(out, job.digest(), ids)
    if write_manifests:
        try:
            # Workers still holding samples rewrite it when they finish.
            status = write_manifest(out, job, shard_t, ids, stats, others_running=bool(
                stats["held_elsewhere"] and not stats["failed"] and stopped is None))
        except OSError as exc:
            stopped = stopped or ds.OutputError(f"{out / ds.manifest_name(shard_t)}: cannot "
                                                f"write the manifest ({exc.strerror or exc})")
    if stopped is not None:
        raise ds.OutputError(f"{stopped}; stopped after rendering {stats['rendered']} "
                             f"sample(s): the folder stays resumable (run the same command "
                             "again once it can be written)")
    log(f"nimble batch: {status}: rendered {stats['rendered']}, skipped {stats['skipped']}, "
        f"held by other workers {stats['held_elsewhere']}, failed {stats['failed']} in "
        f"{stats['wall_seconds']:.1f} s"
        + (f"; poses rejected: {stats['pose_rejection_rate']:.0%} of {stats['pose_draws']} "
           "draws" if stats.get("pose_draws") else ""))
    return dict(stats, status=status, rendered_ids=rendered)


def _render_all(job, model, out, settings, todo, stats, rendered, force, t_start):
    """Render the samples ``todo`` ((index, frame or None, id) each) in order, each under
    its claim (a sample another worker
    holds is skipped), counting into ``stats`` and ``rendered``. The renderer is made (or
    reused) at the first sample to render. A failing sample is reported and skipped; a write
    failure that the next sample would hit too (full or read-only disk) stops the loop:
    returns that OutputError (None when all were tried)."""
    builder, log, backend, threads = settings
    digest = job.digest()
    renderer = None
    done_s = 0.0
    for k, (i, frame, sid) in enumerate(todo, 1):  # frame: None for a still
        claim = dclaims.try_claim(out, sid)
        if claim is None:
            stats["held_elsewhere"] += 1
            log(f"[{k}/{len(todo)}] {sid}: claimed by another worker")
            continue
        try:
            if not force and ds.sample_complete(out, sid, digest):  # finished meanwhile
                stats["skipped"] += 1
                continue
            dworkers.remove_temps_of(out, sid)
            if renderer is None:
                renderer = renderer_for(job, model, out, builder, log, backend, threads)
                stats["setup_seconds"] = round(renderer.setup_seconds, 4)
            dt, rs = renderer.render_sample(i, frame=frame, claim=claim)
        except ClaimLost:
            stats["held_elsewhere"] += 1
            log(f"[{k}/{len(todo)}] {sid}: taken over by another worker; skipped")
            continue
        except Exception as exc:  # noqa: BLE001 - report, keep going, fail at the end
            stats["failed"] += 1
            log(f"[{k}/{len(todo)}] {sid}: FAILED: {type(exc).__name__}: {exc}")
            if ds.is_fatal_write_error(exc):
                return ds.OutputError(f"{sid}: cannot write ({exc.strerror or exc})")
            try:
                ds.probe_writable(out)
            except ds.OutputError as probe:
                return probe
            continue
        finally:
            claim.release()
        stats["rendered"] += 1
        stats["render_seconds"] += rs
        rendered.append(sid)
        done_s += dt
        eta = done_s / len(rendered) * (len(todo) - k)
        log(f"[{k}/{len(todo)}] {sid}: {dt:.2f} s (Cycles {rs:.2f} s) | elapsed "
            f"{ds.format_eta(time.perf_counter() - t_start)} | ETA {ds.format_eta(eta)}")
    return None


def finish_manifest(job_path, out_dir, shard="0/1"):
    """Write the manifest of a shard whose samples other processes rendered (the status from
    disk); returns it."""
    job, shard_t, _ = validate(job_path, out_dir, shard)
    ids = seq.unit_ids(job, ds.shard_indices(job.indices(), shard_t))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_manifest(out, job, shard_t, ids, {"planned": len(ids)})
    return json.loads((out / ds.manifest_name(shard_t)).read_text())
