"""A small PNG reader and writer on numpy and zlib (no imaging library at run time).

Reads 8- and 16-bit grey, grey+alpha, RGB and RGBA images, non-interlaced, with every row
filter (what Blender and most writers produce); writes 8- or 16-bit grey or RGB(A) with no
filter (masks and id maps, which compress well as they are).
"""

import struct
import zlib

import numpy as np

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}  # colour type -> channels


class PNGError(ValueError):
    """Not a PNG this reader handles; the message says why."""


def _chunks(data, where):
    if data[:8] != _SIGNATURE:
        raise PNGError(f"{where}: not a PNG file")
    pos = 8
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        if len(body) != length:
            raise PNGError(f"{where}: truncated {kind.decode('latin1')} chunk")
        yield kind, body
        pos += 12 + length
        if kind == b"IEND":
            return
    raise PNGError(f"{where}: no IEND chunk (truncated file)")


def _paeth_row(line, prior, bpp):
    """Undo the Paeth filter of one row in place (bytearrays)."""
    for i in range(len(line)):
        a = line[i - bpp] if i >= bpp else 0
        b = prior[i]
        c = prior[i - bpp] if i >= bpp else 0
        p = a + b - c
        pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
        pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
        line[i] = (line[i] + pred) & 0xFF


def _average_row(line, prior, bpp):
    for i in range(len(line)):
        a = line[i - bpp] if i >= bpp else 0
        line[i] = (line[i] + ((a + prior[i]) >> 1)) & 0xFF


def read_png(path_or_bytes):
    """PNG -> array (H, W) or (H, W, C), uint8 or uint16."""
    if isinstance(path_or_bytes, (bytes, bytearray)):
        data, where = bytes(path_or_bytes), "<bytes>"
    else:
        where = str(path_or_bytes)
        try:
            with open(path_or_bytes, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise PNGError(f"{where}: cannot read ({exc.strerror})") from None
    header, idat = None, []
    for kind, body in _chunks(data, where):
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
    if header is None:
        raise PNGError(f"{where}: no IHDR chunk")
    width, height, depth, colour, _, _, interlace = header
    if colour not in _CHANNELS or depth not in (8, 16) or interlace:
        raise PNGError(f"{where}: unsupported PNG (colour type {colour}, bit depth {depth}, "
                       f"interlace {interlace}); expected 8/16-bit grey/RGB(A), not interlaced")
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as exc:
        raise PNGError(f"{where}: corrupt image data ({exc})") from None
    channels = _CHANNELS[colour]
    bpp = channels * depth // 8
    stride = width * bpp
    if len(raw) != height * (stride + 1):
        raise PNGError(f"{where}: image data has {len(raw)} bytes, expected "
                       f"{height * (stride + 1)}")
    rows = np.frombuffer(raw, np.uint8).reshape(height, stride + 1)
    filters = rows[:, 0]
    out = rows[:, 1:].copy()
    if filters.max(initial=0) > 4:
        raise PNGError(f"{where}: unknown row filter {int(filters.max())}")
    prior = np.zeros(stride, np.uint8)
    for y in range(height):
        f = filters[y]
        line = out[y]
        if f == 1:  # Sub: a running sum per byte position modulo the pixel size
            for k in range(bpp):
                line[k::bpp] = np.cumsum(line[k::bpp], dtype=np.uint8)
        elif f == 2:  # Up
            line += prior
        elif f in (3, 4):
            buf = bytearray(line.tobytes())
            (_average_row if f == 3 else _paeth_row)(buf, prior.tobytes(), bpp)
            line[:] = np.frombuffer(bytes(buf), np.uint8)
        prior = line
    if depth == 16:
        img = out.view(">u2").astype(np.uint16).reshape(height, width, channels)
    else:
        img = out.reshape(height, width, channels)
    return img[..., 0] if channels == 1 else img


def _chunk(kind, body):
    return (struct.pack(">I", len(body)) + kind + body
            + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))


def png_bytes(image):
    """Array (H, W) or (H, W, C) (C in 1..4), uint8 or uint16 -> PNG bytes."""
    img = np.asarray(image)
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"png: expected uint8 or uint16, got {img.dtype}")
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or not 1 <= img.shape[2] <= 4:
        raise ValueError(f"png: expected (H, W) or (H, W, 1..4), got {np.asarray(image).shape}")
    h, w, c = img.shape
    colour = {1: 0, 2: 4, 3: 2, 4: 6}[c]
    depth = 16 if img.dtype == np.uint16 else 8
    data = img.astype(">u2").tobytes() if depth == 16 else img.tobytes()
    stride = w * c * depth // 8
    rows = np.frombuffer(data, np.uint8).reshape(h, stride)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rows], axis=1).tobytes()
    return (_SIGNATURE + _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0, 0))
            + _chunk(b"IDAT", zlib.compress(raw, 6)) + _chunk(b"IEND", b""))


def write_png(path, image):
    with open(path, "wb") as fh:
        fh.write(png_bytes(image))
    return path
