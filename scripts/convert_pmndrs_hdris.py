"""Convert the photographed HDR environments of the npm package ``@pmndrs/assets`` into
``hdri/photo/*.exr`` and their entries in ``hdri/hdri.json``.

    .venv/bin/python scripts/convert_pmndrs_hdris.py [--package pmndrs-assets-1.7.0.tgz]
    .venv/bin/python scripts/convert_pmndrs_hdris.py --check

The package (CC0-1.0) carries 18 Poly Haven HDRIs (CC0) as base64 ``data:`` URLs in JavaScript
modules (``hdri/<name>.exr.js``): 512 × 256 EXRs with lossy DWAB compression. Without
``--package`` the tool runs ``npm pack @pmndrs/assets@1.7.0`` in a temporary folder.

Per map: decode, drop the negative values the lossy encoding leaves, repair the sun or lamp
where the encoding broke it, and write a half-float RGB EXR (ZIP, lossless) with its
calibrated strength and white-balance gains (``nimble_addon.lighting``).

Repair. DWAB codes colour in 8 × 8 blocks of a non-linear luminance/chroma transform; at a
sun or bare lamp (thousands of times the sky) the chroma quantization leaves one channel
hundreds of times the others (a blue or red sun). Where a pixel's largest channel exceeds
``HOT_FACTOR`` × the map's 99.9th percentile luminance, it and the bright pixels within
``RING_PX[0]`` of it get the mean colour of the ring ``RING_PX`` pixels away (the sky or room
around the sun or lamp), keeping each pixel's largest channel as its magnitude.

``--check`` rebuilds every map in memory and compares it with the files, bit for bit.
"""

import argparse
import base64
import json
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from nimble_addon.lighting import LUMINANCE, map_stats  # noqa: E402

PACKAGE = "@pmndrs/assets@1.7.0"
OUT_DIR = ROOT / "hdri" / "photo"
CATALOGUE = ROOT / "hdri" / "hdri.json"
HOT_FACTOR = 20.0
RING_PX = (4, 10)
#: pmndrs name -> catalogue name (the synthetic maps already have a "studio").
RENAME = {"studio": "photo_studio"}
DESCRIPTIONS = {
    "apartment": "photographed: apartment interior, window daylight",
    "bridge": "photographed: outdoor, under a bridge, daylight",
    "city": "photographed: city square, overcast daylight",
    "dawn": "photographed: open landscape at dawn, low warm sun",
    "esplanade": "photographed: outdoor esplanade, sunny",
    "forest": "photographed: forest slope, diffuse daylight",
    "hall": "photographed: hall interior, ceiling lights",
    "lab": "photographed: laboratory interior, fluorescent lights",
    "lobby": "photographed: lobby interior, window and lamps",
    "night": "photographed: outdoor at night, dim artificial light",
    "park": "photographed: park, low sun",
    "sky": "photographed: open sky, sunny",
    "studio": "photographed: small photo studio, softboxes",
    "sunrise": "photographed: outdoor at sunrise, low sun",
    "sunset": "photographed: outdoor at sunset, low red sun",
    "venice": "photographed: Venice waterfront, soft evening light",
    "warehouse": "photographed: empty warehouse, skylights",
    "workshop": "photographed: workshop interior, lamps and windows",
}
SOURCE = ("Poly Haven (polyhaven.com), CC0, as resized by the npm package @pmndrs/assets 1.7.0 "
          "(CC0-1.0); converted by scripts/convert_pmndrs_hdris.py")


def package_tgz(path=None):
    """The package tarball (downloaded with ``npm pack`` when no path is given)."""
    if path:
        return Path(path)
    tmp = Path(tempfile.mkdtemp(prefix="pmndrs_"))
    try:
        subprocess.run(["npm", "pack", PACKAGE], cwd=tmp, check=True, stdout=subprocess.DEVNULL)
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SystemExit(f"npm pack failed ({exc}); pass --package with the tarball") from None
    return next(tmp.glob("*.tgz"))


def read_maps(tgz):
    """{pmndrs name: EXR bytes} from the package's ``hdri/*.exr.js`` modules."""
    out = {}
    with tarfile.open(tgz) as tar:
        for m in tar.getmembers():
            hit = re.fullmatch(r"package/hdri/([a-z_]+)\.exr\.js", m.name)
            if hit:
                text = tar.extractfile(m).read().decode("ascii")
                b64 = re.search(r"base64,([A-Za-z0-9+/=]+)", text).group(1)
                out[hit.group(1)] = base64.b64decode(b64)
    if len(out) != len(DESCRIPTIONS):
        raise SystemExit(f"{tgz}: expected {len(DESCRIPTIONS)} HDRIs, found {sorted(out)}")
    return out


def decode_exr(data):
    import OpenEXR

    with tempfile.NamedTemporaryFile(suffix=".exr") as fh:
        fh.write(data)
        fh.flush()
        with OpenEXR.File(fh.name) as f:
            return np.asarray(f.channels()["RGB"].pixels, dtype=np.float64)


def _grow(mask, steps):
    """Dilate a map mask by ``steps`` pixels (4-neighbourhood, wrapping around in u)."""
    for _ in range(steps):
        g = mask.copy()
        g[1:] |= mask[:-1]
        g[:-1] |= mask[1:]
        mask = g | np.roll(mask, 1, axis=1) | np.roll(mask, -1, axis=1)
    return mask


def repair(img):
    """(H, W, 3) -> (repaired (H, W, 3), number of pixels repaired)."""
    img = np.maximum(img, 0.0)
    peak = img.max(axis=-1)
    ref = np.percentile(img @ LUMINANCE, 99.9)
    hot = peak > HOT_FACTOR * ref
    if not hot.any():
        return img, 0
    # The broken chroma spreads a few pixels beyond the hot core: take the colour from a ring
    # RING_PX[0]..RING_PX[1] pixels away, of pixels that are not bright themselves.
    ring = _grow(hot, RING_PX[1]) & ~_grow(hot, RING_PX[0]) & (peak < 5.0 * ref)
    colour = img[ring].sum(axis=0)
    colour = colour / colour.max()
    fix = _grow(hot, RING_PX[0]) & (peak > 5.0 * ref)
    out = img.copy()
    out[fix] = peak[fix, None] * colour
    return out, int(fix.sum())


def to_half(img):
    if img.max() >= 65504:
        raise ValueError("radiance does not fit a half float")
    return np.ascontiguousarray(img.astype(np.float16))


def build(tgz):
    """{catalogue name: (half image (H, W, 3), catalogue entry)}."""
    out = {}
    for name, data in sorted(read_maps(tgz).items()):
        img, n_fixed = repair(decode_exr(data))
        half = to_half(img)
        stats = map_stats(half.astype(np.float64))
        cat = RENAME.get(name, name)
        out[cat] = (half, {
            "file": f"photo/{cat}.exr",
            "kind": "photo",
            "description": DESCRIPTIONS[name],
            "source": SOURCE,
            "licence": "CC0-1.0",
            "size": [int(img.shape[1]), int(img.shape[0])],
            "strength": round(stats["strength"], 6),
            "white_balance": [round(g, 5) for g in stats["white_balance"]],
            "repaired_pixels": n_fixed,
            "units": "relative radiance (linear Rec.709)",
        })
    return out


def write_exr(path, half):
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGB": half}).write(str(path))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--package", help="the npm tarball (default: npm pack " + PACKAGE + ")")
    ap.add_argument("--check", action="store_true",
                    help="rebuild in memory and compare with hdri/photo and hdri/hdri.json")
    a = ap.parse_args(argv)
    maps = build(package_tgz(a.package))
    cat = json.loads(CATALOGUE.read_text()) if CATALOGUE.is_file() else {}
    if a.check:
        import OpenEXR

        bad = []
        for name, (half, info) in maps.items():
            p = ROOT / "hdri" / info["file"]
            with OpenEXR.File(str(p)) as f:
                disk = np.asarray(f.channels()["RGB"].pixels)
            if disk.shape != half.shape or not np.array_equal(disk.view(np.uint16),
                                                              half.view(np.uint16)):
                bad.append(f"{p.name}: pixels differ")
            if cat.get(name) != info:
                bad.append(f"hdri.json[{name!r}] differs")
        print("\n".join(bad) or f"{len(maps)} maps identical")
        return 1 if bad else 0
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    total = 0
    for name, (half, info) in maps.items():
        p = ROOT / "hdri" / info["file"]
        write_exr(p, half)
        cat[name] = info
        total += p.stat().st_size
        print(f"{name}: {p.stat().st_size / 1e3:.0f} kB, strength {info['strength']:.4g}, "
              f"white balance {info['white_balance']}, repaired {info['repaired_pixels']} px")
    CATALOGUE.write_text(json.dumps(cat, indent=1, sort_keys=True) + "\n")
    print(f"{len(maps)} maps, {total / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
