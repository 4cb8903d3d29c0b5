"""The capture post-step: sensor noise (``nimble_addon.capture.add_sensor_noise``) and JPEG
compression applied to the rendered image before it is written as the sample's PNG."""

import os
import tempfile
from pathlib import Path

import numpy as np

import bpy

from ..nimble_addon import capture as cap


def _load_pixels(path):
    img = bpy.data.images.load(str(path))
    try:
        w, h = img.size
        px = np.empty(w * h * img.channels, dtype=np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h, w, img.channels)[..., :3].astype(np.float64)
    finally:
        bpy.data.images.remove(img)


def _image_from(rgb, name):
    h, w, _ = rgb.shape
    img = bpy.data.images.new(name, w, h, alpha=False)
    rgba = np.ones((h, w, 4), dtype=np.float32)
    rgba[..., :3] = rgb
    img.pixels.foreach_set(rgba.ravel())
    return img


def save(scene, path, capture, save_png):
    """Write the render as a PNG at ``path`` with the sample's noise and JPEG compression.
    save_png(scene, path) writes the render result as an 8-bit PNG."""
    tmp = Path(tempfile.mkdtemp(prefix="nimble_capture_"))
    try:
        raw = tmp / "render.png"
        save_png(scene, raw)
        rgb = _load_pixels(raw)
        if capture.get("noise"):
            n = capture["noise"]
            rgb = cap.add_sensor_noise(rgb, n["read"], n["seed"])
        img = _image_from(rgb, "NIMBLE capture")
        try:
            q = capture.get("jpeg_quality")
            if q:
                jpg = tmp / "render.jpg"
                img.file_format = "JPEG"
                img.filepath_raw = str(jpg)
                img.save(filepath=str(jpg), quality=int(q))
                bpy.data.images.remove(img)
                img = _image_from(_load_pixels(jpg), "NIMBLE capture")
            img.file_format = "PNG"
            img.filepath_raw = str(path)
            img.save(filepath=str(path))
        finally:
            if img.name in bpy.data.images:
                bpy.data.images.remove(img)
    finally:
        for p in tmp.iterdir():
            os.unlink(p)
        tmp.rmdir()
