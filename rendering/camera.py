"""Camera: automatic framing of the hand from a given or random direction, and the camera's
OpenCV intrinsics/extrinsics (``nimble_addon.dataset`` does the maths; this file reads and
writes Blender cameras)."""

import math

import numpy as np

import bpy
from mathutils import Matrix

from ..nimble_addon import dataset as ds

CAMERA_NAME = "NIMBLE Camera"


def ensure_camera(scene, name=CAMERA_NAME):
    cam = scene.objects.get(name)
    if cam is None or cam.type != "CAMERA":
        data = bpy.data.cameras.new(name)
        cam = bpy.data.objects.new(name, data)
        scene.collection.objects.link(cam)
    cam.data.type = "PERSP"
    cam.data.sensor_fit = "AUTO"
    cam.data.shift_x = cam.data.shift_y = 0.0
    cam.data.clip_start = 0.005
    cam.data.clip_end = 100.0
    scene.camera = cam
    return cam


def camera_matrices(scene, cam=None):
    """(K (3, 3), world_to_camera (4, 4)) of the scene camera, OpenCV convention."""
    cam = cam or scene.camera
    r = scene.render
    scale = r.resolution_percentage / 100.0
    w, h = int(r.resolution_x * scale), int(r.resolution_y * scale)
    if abs(r.pixel_aspect_x - r.pixel_aspect_y) > 1e-9:
        raise ValueError("non-square pixels are not supported")
    d = cam.data
    fit = d.sensor_fit
    sensor = d.sensor_height if fit == "VERTICAL" else d.sensor_width
    K = ds.intrinsics(w, h, d.lens, sensor, fit, (d.shift_x, d.shift_y))
    return K, ds.world_to_camera_opencv(np.array(cam.matrix_world))


def frame_hand(scene, points, direction=None, azimuth=None, elevation=None, roll_deg=0.0,
               focal_mm=50.0, margin=0.08, rng=None, cam=None):
    """Aim the scene camera at ``points`` (N, 3) world metres (e.g. the skin vertices) from
    ``direction`` (3,) (towards the camera), or from azimuth/elevation degrees, or from a
    random direction (``rng``: a numpy Generator), and move it so they fill the frame with
    ``margin``. Returns the camera object."""
    cam = cam or ensure_camera(scene)
    cam.data.lens = float(focal_mm)
    if direction is None:
        if azimuth is None or elevation is None:
            rng = rng if rng is not None else np.random.default_rng()
            v = rng.standard_normal(3)
            direction = v / np.linalg.norm(v)
        else:
            direction = ds.direction_from_angles(azimuth, elevation)
    r = scene.render
    scale = r.resolution_percentage / 100.0
    w, h = int(r.resolution_x * scale), int(r.resolution_y * scale)
    d = cam.data
    sensor = d.sensor_height if d.sensor_fit == "VERTICAL" else d.sensor_width
    K = ds.intrinsics(w, h, d.lens, sensor, d.sensor_fit, (d.shift_x, d.shift_y))
    m = ds.frame_points(points, direction, K, (w, h), margin=margin,
                        roll=math.radians(roll_deg))
    cam.matrix_world = Matrix(m.tolist())
    extent = np.linalg.norm(np.ptp(np.asarray(points), axis=0))
    dist = float(np.linalg.norm(m[:3, 3] - np.asarray(points).mean(axis=0)))
    d.clip_start = max(1e-4, 0.1 * (dist - extent))
    d.clip_end = 10 * (dist + extent)
    return cam


def set_depth_of_field(scene, dof, focus_point, cam=None):
    """Depth of field focused on ``focus_point`` (3,) world metres with ``dof["f_stop"]``;
    ``dof=None`` turns it off."""
    cam = cam or ensure_camera(scene)
    d = cam.data.dof
    if not dof:
        d.use_dof = False
        return cam
    d.use_dof = True
    d.focus_object = None
    origin = np.array(cam.matrix_world)[:3, 3]
    forward = -np.array(cam.matrix_world)[:3, 2]
    d.focus_distance = float(max((np.asarray(focus_point) - origin) @ forward, 1e-3))
    d.aperture_fstop = float(dof["f_stop"])
    return cam


def set_motion_blur(scene, objects, motion, size):
    """Motion blur of moving ``objects``: ``motion`` = {"travel": fraction of ``size`` (m),
    "direction": (3,)} over a shutter of one frame centred on the current frame (keyframed
    locations one frame before and after, so the current frame is the rest position).
    ``motion=None`` turns it off and removes the keyframes."""
    frame = scene.frame_current
    for obj in objects:  # only the keyframes set here (a rig's drivers stay)
        if obj.get("nimble_motion") and obj.animation_data is not None:
            act = obj.animation_data.action
            obj.animation_data.action = None
            if act is not None and act.users == 0:
                bpy.data.actions.remove(act)
            del obj["nimble_motion"]
    if not motion:
        scene.render.use_motion_blur = False
        return
    scene.render.use_motion_blur = True
    scene.render.motion_blur_shutter = 1.0
    step = np.asarray(motion["direction"], dtype=np.float64) * motion["travel"] * size
    for obj in objects:
        base = np.array(obj.location)
        for df in (-1, 1):
            obj.location = (base + df * step).tolist()
            obj.keyframe_insert("location", frame=frame + df)
        obj.location = base.tolist()  # the interpolation is symmetric: frame = the rest
        obj["nimble_motion"] = True
