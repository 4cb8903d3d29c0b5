"""The numpy PNG reader/writer: round trips, every row filter, and agreement with Blender's
own decoding of a PNG Blender wrote."""

import struct
import zlib

import numpy as np
import pytest

from conftest import ROOT
from nimble_addon.png_io import PNGError, png_bytes, read_png


def filtered_png(img, filters):
    """An 8-bit PNG of img (H, W, C) with the given filter type per row (encoder per spec)."""
    h, w, c = img.shape
    raw = img.astype(np.int64).reshape(h, w * c)
    out = bytearray()
    prior = np.zeros(w * c, np.int64)
    for y in range(h):
        line, f = raw[y], filters[y % len(filters)]
        left = np.concatenate([np.zeros(c, np.int64), line[:-c]])
        upleft = np.concatenate([np.zeros(c, np.int64), prior[:-c]])
        if f == 0:
            enc = line
        elif f == 1:
            enc = line - left
        elif f == 2:
            enc = line - prior
        elif f == 3:
            enc = line - (left + prior) // 2
        else:
            p = left + prior - upleft
            pa, pb, pc = np.abs(p - left), np.abs(p - prior), np.abs(p - upleft)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prior, upleft))
            enc = line - pred
        out.append(f)
        out += (enc % 256).astype(np.uint8).tobytes()
        prior = line

    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(
            ">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    colour = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(bytes(out))) + chunk(b"IEND", b""))


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_every_filter_decodes(channels):
    rng = np.random.default_rng(channels)
    img = rng.integers(0, 256, (9, 11, channels), dtype=np.uint8)
    got = read_png(filtered_png(img, [0, 1, 2, 3, 4]))
    np.testing.assert_array_equal(got, img[..., 0] if channels == 1 else img)


def test_round_trip_8_and_16_bit():
    rng = np.random.default_rng(0)
    for img in (rng.integers(0, 256, (5, 7), dtype=np.uint8),
                rng.integers(0, 65536, (4, 6, 3), dtype=np.uint16)):
        np.testing.assert_array_equal(read_png(png_bytes(img)), img)


def test_bad_files_are_refused(tmp_path):
    with pytest.raises(PNGError, match="not a PNG"):
        read_png(b"GIF89a....")
    data = png_bytes(np.zeros((4, 4), np.uint8))
    with pytest.raises(PNGError, match="truncated|IEND"):
        read_png(data[:-20])
    with pytest.raises(PNGError, match="cannot read"):
        read_png(tmp_path / "missing.png")


def test_agrees_with_blender_on_a_png_blender_wrote():
    bpy = pytest.importorskip("bpy")
    path = ROOT / "docs" / "images" / "render_demo.png"
    img = bpy.data.images.load(str(path))
    try:
        px = np.array(img.pixels[:], dtype=np.float32).reshape(img.size[1], img.size[0],
                                                                img.channels)[::-1]
    finally:
        bpy.data.images.remove(img)
    ours = read_png(path)
    np.testing.assert_array_equal(np.rint(px[..., :ours.shape[2]] * 255).astype(np.uint8), ours)
