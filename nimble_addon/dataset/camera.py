"""Camera maths, numpy only: Blender camera <-> OpenCV intrinsics and extrinsics, pinhole
projection, look-at and framing cameras, forearm-clear view directions.

Conventions (see ``docs/RENDERING.md``):

- Blender camera frame: x right, y up, looking along -z. ``camera_to_world`` matrices in this
  module are Blender's ``camera.matrix_world`` (4 x 4, column vectors, metres).
- OpenCV camera frame: x right, y down, z forward. ``world_to_camera`` (4 x 4) maps world
  metres to that frame: ``world_to_camera = diag(1, -1, -1, 1) @ inv(camera_to_world)``.
- Pixels: OpenCV's convention, the centre of the top-left pixel is (0, 0), so an image of
  W x H pixels spans [-0.5, W - 0.5] x [-0.5, H - 0.5] and an untilted centred camera has
  ``cx = W / 2 - 0.5``. ``u = fx * X / Z + cx``, ``v = fy * Y / Z + cy``.
"""

import math

import numpy as np

#: Blender camera frame (x right, y up, -z forward) <-> OpenCV (x right, y down, z forward).
BLENDER_TO_OPENCV_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])
BLENDER_TO_OPENCV_CAMERA.setflags(write=False)


def intrinsics(width, height, focal_mm, sensor_mm=36.0, sensor_fit="AUTO", shift=(0.0, 0.0)):
    """OpenCV intrinsics K (3, 3) of a Blender perspective camera (square pixels).

    width, height: image size in pixels; focal_mm: lens; sensor_mm: sensor size along the
    fitted axis (Blender's ``sensor_width`` for AUTO/HORIZONTAL, ``sensor_height`` for
    VERTICAL); shift: Blender's (shift_x, shift_y), in units of the larger image side.
    """
    width, height = int(width), int(height)
    if width <= 0 or height <= 0 or focal_mm <= 0 or sensor_mm <= 0:
        raise ValueError("intrinsics: sizes and focal length must be positive")
    fit = sensor_fit.upper()
    if fit == "AUTO":
        fit = "HORIZONTAL" if width >= height else "VERTICAL"
    if fit not in ("HORIZONTAL", "VERTICAL"):
        raise ValueError(f"sensor_fit: expected AUTO, HORIZONTAL or VERTICAL, got {sensor_fit!r}")
    fitted = width if fit == "HORIZONTAL" else height
    f_px = focal_mm / sensor_mm * fitted
    big = max(width, height)
    cx = width / 2.0 - 0.5 - shift[0] * big
    cy = height / 2.0 - 0.5 + shift[1] * big
    return np.array([[f_px, 0.0, cx], [0.0, f_px, cy], [0.0, 0.0, 1.0]])


def world_to_camera_opencv(camera_to_world):
    """Blender ``camera.matrix_world`` (4, 4) -> OpenCV world_to_camera (4, 4)."""
    m = np.asarray(camera_to_world, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"camera_to_world: expected (4, 4), got {m.shape}")
    # Blender's matrix_world may carry scale; normalize the rotation columns.
    rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0, keepdims=True)
    rigid = np.eye(4)
    rigid[:3, :3] = rot
    rigid[:3, 3] = m[:3, 3]
    inv = np.eye(4)
    inv[:3, :3] = rot.T
    inv[:3, 3] = -rot.T @ m[:3, 3]
    return BLENDER_TO_OPENCV_CAMERA @ inv


def project(points, K, world_to_camera):
    """Pinhole projection in the OpenCV convention.

    points: (..., N, 3) world; K: (3, 3); world_to_camera: (4, 4)
    -> (uv (..., N, 2) pixels, depth (..., N) metres along +z).
    """
    p = np.asarray(points, dtype=np.float64)
    w2c = np.asarray(world_to_camera, dtype=np.float64)
    cam = p @ w2c[:3, :3].T + w2c[:3, 3]
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = cam[..., :2] / z[..., None]
    K = np.asarray(K, dtype=np.float64)
    uv = xy @ K[:2, :2].T + K[:2, 2]
    return uv, z


def look_at(eye, target, up=(0.0, 0.0, 1.0), roll=0.0):
    """Blender ``camera_to_world`` (4, 4) for a camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that appears up in the image (before ``roll``, radians,
    counter-clockwise as seen by the camera)."""
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    n = np.linalg.norm(forward)
    if n == 0:
        raise ValueError("look_at: eye and target coincide")
    forward /= n
    up = np.asarray(up, dtype=np.float64)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-8:  # looking straight along up: pick another up
        right = np.cross(forward, [0.0, 1.0, 0.0] if abs(forward[1]) < 0.9 else [1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    if roll:
        c, s = math.cos(roll), math.sin(roll)
        right, cam_up = c * right + s * cam_up, -s * right + c * cam_up
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, cam_up, -forward, eye
    return m


def direction_from_angles(azimuth_deg, elevation_deg):
    """Unit vector from the target towards the camera: azimuth about +z from +x, elevation
    above the x-y plane (degrees)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def frame_points(points, direction, K, image_size, margin=0.08, up=(0.0, 0.0, 1.0), roll=0.0,
                 recenter=True):
    """Place a camera looking along ``-direction`` so that all ``points`` fit the image.

    points: (N, 3) world; direction: (3,) from the points towards the camera; K: (3, 3);
    image_size: (W, H); margin: fraction of the half-size kept free on every side.
    The camera keeps its orientation; the distance is the smallest at which every point is
    inside the (shrunk) frustum, and with ``recenter`` the camera is slid sideways so the
    points' projected box is centred. Returns Blender ``camera_to_world`` (4, 4).
    """
    pts = np.asarray(points, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    w, h = image_size
    K = np.asarray(K, dtype=np.float64)
    # Half-angle tangents of the frustum, from the principal point to the nearer image edge.
    tx = min(K[0, 2] + 0.5, w - 0.5 - K[0, 2]) / K[0, 0] * (1.0 - margin)
    ty = min(K[1, 2] + 0.5, h - 0.5 - K[1, 2]) / K[1, 1] * (1.0 - margin)
    rot = look_at(centre + d, centre, up=up, roll=roll)[:3, :3]
    r, u, f = rot[:, 0], rot[:, 1], -rot[:, 2]  # right, up, forward (= -direction)
    pr, pu, pf = pts @ r, pts @ u, pts @ f
    # Camera at c = a r + b u + e f. A point fits when |(pr - a)| <= tx (pf - e) and
    # |(pu - b)| <= ty (pf - e): linear in (a, b, e); the nearest camera (largest e) that
    # fits, centred in the remaining freedom, is closed-form.
    if recenter:
        a1, a2 = np.max(pr - tx * pf), np.min(pr + tx * pf)
        b1, b2 = np.max(pu - ty * pf), np.min(pu + ty * pf)
        e = min((a2 - a1) / (2 * tx), (b2 - b1) / (2 * ty))
        a, b = 0.5 * (a1 + a2), 0.5 * (b1 + b2)
    else:
        a, b = centre @ r, centre @ u
        e = min(np.min(pf - np.abs(pr - a) / tx), np.min(pf - np.abs(pu - b) / ty))
    cam = np.eye(4)
    cam[:3, :3] = rot
    cam[:3, 3] = a * r + b * u + e * f
    return cam


def clear_of_forearm(direction, joints_3d, clearance_deg):
    """Keep a camera direction (3,) (target -> camera) at least ``clearance_deg`` away from
    the forearm axis (from the middle-finger knuckle, joint 11, through the wrist, joint 0):
    a direction inside that cone is mirrored across the plane normal to the axis (a view
    from the fingertips' side instead of from inside the arm). Deterministic."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    j = np.asarray(joints_3d, dtype=np.float64)
    f = j[0] - j[11]
    if np.linalg.norm(f) == 0 or clearance_deg <= 0:
        return d
    f = f / np.linalg.norm(f)
    if d @ f > math.cos(math.radians(clearance_deg)):
        d = d - 2 * (d @ f) * f
    return d
