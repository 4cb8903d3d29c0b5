"""Build the add-on's HDR environment maps (``hdri/*.exr`` + ``hdri/hdri.json``), reproducibly.

Radiance is synthesized in numpy from physical values and written as half-float RGB EXR (ZIP)
with OpenEXR; colours come from ``nimble_addon.colour``, as the scene lamps' do (chromaticity and
colour temperature -> linear Rec.709, the working space of Blender's default colour management).
Pixel values are luminance in units of 10 000 cd/m^2 (so the sun disc still fits in half floats);
``hdri.json`` gives each map a ``strength`` that exposes it like the others (see
``calibrated_strength``).

    .venv/bin/python scripts/make_hdris.py            # writes hdri/
    .venv/bin/python scripts/make_hdris.py --check    # rebuilds in memory, compares

Maps (equirectangular, 1024 x 512 by default; Blender's convention: the image centre looks
along +x, u = 0.5 - atan2(y, x) / 2 pi, row v = acos(z) / pi from the top):

- ``studio``: a dark backdrop and floor, a large key softbox, a fill and a strip rim light.
- ``outdoor``: a clear sky after Preetham, Shirley & Smits, "A Practical Analytic Model for
  Daylight" (SIGGRAPH 1999): Perez luminance and chromaticity distributions with their
  turbidity fits and zenith formulas; a sun at 35 degrees elevation whose direct normal
  illuminance follows a Beer-Lambert air-mass attenuation (E0 = 128 klx, per-air-mass
  transmittance 0.75), spread over a 1-degree-radius disc with the illuminance preserved;
  and a Lambertian ground (albedo 0.18) lit by sun and sky.
- ``interior``: a 5 x 5 x 2.7 m room seen from 1 m above the floor: overcast daylight through a
  window (4000 cd/m^2, 6500 K), a warm ceiling lamp (3000 K), walls, ceiling and a wooden floor
  whose radiance is albedo x an irradiance that falls off with distance from the window.
"""

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image  # a build requirement (requirements-build.txt)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from nimble_addon.colour import cct_rgb, xy_to_linear_rgb  # noqa: E402 - after the path
from nimble_addon.lighting import fibonacci_sphere  # noqa: E402
UNIT_CD_M2 = 10_000.0  # one pixel unit = 10 000 cd/m^2


def directions(width, height):
    """Unit world directions (H, W, 3) of the pixel centres, and their solid angles (H, W)."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    phi = (0.5 - u) * 2 * np.pi
    theta = v * np.pi
    st = np.sin(theta)
    d = np.stack(
        np.broadcast_arrays(
            st[:, None] * np.cos(phi)[None], st[:, None] * np.sin(phi)[None], np.cos(theta)[:, None]
        ),
        axis=-1,
    )
    omega = (2 * np.pi / width) * (np.pi / height) * st[:, None] * np.ones((1, width))
    return d, omega


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def from_angles(azimuth_deg, elevation_deg):
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def rect_light(d, centre, width_deg, height_deg, soft_deg=2.0):
    """Weight (H, W) in [0, 1] of a rectangle of the given angular size centred on ``centre``
    (its long axes horizontal and 'vertical' as seen from the origin)."""
    c = unit(centre)
    t1 = unit(np.cross([0.0, 0.0, 1.0], c)) if abs(c[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    t2 = np.cross(c, t1)
    dc = d @ c
    a = np.degrees(np.arctan2(d @ t1, dc))
    b = np.degrees(np.arctan2(d @ t2, dc))
    inside = smoothstep(width_deg / 2 + soft_deg, width_deg / 2 - soft_deg, np.abs(a)) * \
        smoothstep(height_deg / 2 + soft_deg, height_deg / 2 - soft_deg, np.abs(b))
    return np.where(dc > 0, inside, 0.0)


# --------------------------------------------------------------------------- the three maps
def make_studio(width, height):
    d, _ = directions(width, height)
    z = d[..., 2]
    grey = np.array([1.0, 1.0, 1.0])
    # A grey seamless backdrop lit to 250..600 cd/m^2 (brighter towards the horizon) and a
    # floor at 200 cd/m^2 (units: 1e4 cd/m^2): about 1/20..1/50 of the key softbox.
    back = (0.025 + 0.035 * np.exp(-np.abs(z) * 3.0))[..., None] * grey
    floor = np.where(z < -0.05, 0.02, 0.0)[..., None] * grey
    img = np.where((z < -0.05)[..., None], floor, back)
    day = cct_rgb(5600)
    lights = [  # (azimuth, elevation, width, height, luminance cd/m^2, colour)
        (35.0, 30.0, 42.0, 30.0, 12_000.0, day),     # key softbox
        (-70.0, 15.0, 50.0, 35.0, 3_000.0, day),     # fill
        (170.0, 40.0, 14.0, 55.0, 20_000.0, day),    # strip rim
        (0.0, 85.0, 40.0, 40.0, 2_000.0, day),       # overhead
    ]
    for az, el, w, h, lum, rgb in lights:
        wgt = rect_light(d, from_angles(az, el), w, h)
        c = unit(from_angles(az, el))
        hotspot = 0.8 + 0.2 * np.clip(d @ c, 0, 1) ** 8
        img = img * (1 - wgt[..., None]) + (wgt * hotspot)[..., None] * rgb * (lum / UNIT_CD_M2)
    return img, {"description": "photo studio: key softbox, fill, strip rim, overhead "
                                "(5600 K); grey backdrop"}


def _perez(theta, gamma, coef):
    a, b, c, dd, e = coef
    return (1 + a * np.exp(b / np.maximum(np.cos(theta), 1e-3))) * \
        (1 + c * np.exp(dd * gamma) + e * np.cos(gamma) ** 2)


def make_outdoor(width, height, sun_azimuth=60.0, sun_elevation=35.0, turbidity=3.0,
                 sun_radius_deg=1.0, ground_albedo=0.18):
    d, omega = directions(width, height)
    T = turbidity
    sun = from_angles(sun_azimuth, sun_elevation)
    ts = math.radians(90.0 - sun_elevation)
    # Preetham et al. 1999, appendix A.2: Perez coefficients and zenith values.
    cY = (0.1787 * T - 1.4630, -0.3554 * T + 0.4275, -0.0227 * T + 5.3251,
          0.1206 * T - 2.5771, -0.0670 * T + 0.3703)
    cx = (-0.0193 * T - 0.2592, -0.0665 * T + 0.0008, -0.0004 * T + 0.2125,
          -0.0641 * T - 0.8989, -0.0033 * T + 0.0452)
    cy = (-0.0167 * T - 0.2608, -0.0950 * T + 0.0092, -0.0079 * T + 0.2102,
          -0.0441 * T - 1.6537, -0.0109 * T + 0.0529)
    chi = (4.0 / 9.0 - T / 120.0) * (math.pi - 2 * ts)
    Yz = ((4.0453 * T - 4.9710) * math.tan(chi) - 0.2155 * T + 2.4192) * 1000.0  # cd/m^2
    t3, t2 = ts ** 3, ts ** 2
    xz = (T * T * (0.00166 * t3 - 0.00375 * t2 + 0.00209 * ts)
          + T * (-0.02903 * t3 + 0.06377 * t2 - 0.03202 * ts + 0.00394)
          + (0.11693 * t3 - 0.21196 * t2 + 0.06052 * ts + 0.25886))
    yz = (T * T * (0.00275 * t3 - 0.00610 * t2 + 0.00317 * ts)
          + T * (-0.04214 * t3 + 0.08970 * t2 - 0.04153 * ts + 0.00516)
          + (0.15346 * t3 - 0.26756 * t2 + 0.06670 * ts + 0.26688))
    z = d[..., 2]
    theta = np.arccos(np.clip(np.maximum(z, 0.0), -1, 1))
    gamma = np.arccos(np.clip(d @ sun, -1, 1))

    def dist(coef, zenith):
        return zenith * _perez(theta, gamma, coef) / _perez(0.0, ts, coef)

    Y = dist(cY, Yz)
    x = dist(cx, xz)
    y = dist(cy, yz)
    sky = xy_to_linear_rgb(np.stack([x, y], axis=-1)) * (Y / UNIT_CD_M2)[..., None]
    sky = np.clip(sky, 0, None)
    up = z > 0
    # Sun: direct normal illuminance by air mass (Kasten & Young 1989), E0 = 128 klx.
    m = 1.0 / (math.sin(math.radians(sun_elevation))
               + 0.50572 * (sun_elevation + 6.07995) ** -1.6364)
    e_dn = 128_000.0 * 0.75 ** m  # lux
    sun_rgb = cct_rgb(5500)
    disc = smoothstep(sun_radius_deg * 1.15, sun_radius_deg * 0.85, np.degrees(gamma)) * up
    # Preserve the illuminance exactly on the discrete grid: sum(L * omega) = E_dn.
    sun_l = e_dn / np.sum(disc * omega)  # cd/m^2
    # Ground: Lambertian, lit by the sun and the sky's horizontal illuminance.
    e_sky_h = float(np.sum((Y * z * omega)[up]))
    e_h = e_dn * math.sin(math.radians(sun_elevation)) + e_sky_h
    ground_rgb = np.array([0.42, 0.36, 0.26]) / 0.365  # a dry-grass/earth tint, Y ~ 1
    ground = ground_rgb * (ground_albedo * e_h / math.pi / UNIT_CD_M2)
    horizon = smoothstep(-0.02, 0.01, z)[..., None]
    img = horizon * sky + (1 - horizon) * ground
    img = img + (disc * sun_l / UNIT_CD_M2)[..., None] * sun_rgb
    info = {
        "description": f"clear sky (Preetham 1999, turbidity {T}) with the sun at "
                       f"{sun_elevation} deg elevation, azimuth {sun_azimuth} deg",
        "sun_direction": [round(float(v), 6) for v in sun],
        "sun_direct_normal_lux": round(e_dn),
        "sky_horizontal_lux": round(e_sky_h),
        "zenith_cd_m2": round(Yz),
    }
    return img, info


def make_interior(width, height):
    d, _ = directions(width, height)
    # Room relative to the viewpoint (metres): walls at x = +-2.5, y = -2 / +3, floor -1,
    # ceiling 1.7.
    lo = np.array([-2.5, -2.0, -1.0])
    hi = np.array([2.5, 3.0, 1.7])
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hi = np.where(d > 0, hi / d, np.inf)
        t_lo = np.where(d < 0, lo / d, np.inf)
    t_axis = np.minimum(t_hi, t_lo)  # (H, W, 3) distance to each pair of walls
    axis = np.argmin(t_axis, axis=-1)
    t = np.min(t_axis, axis=-1)
    p = d * t[..., None]  # hit points
    win_c = np.array([0.0, 3.0, 0.6])
    dist_win = np.linalg.norm(p - win_c, axis=-1)
    # Irradiance from the window, falling off with distance (lux), plus a uniform bounce.
    e = 40.0 + 900.0 / (1.0 + (dist_win / 1.2) ** 2)
    white = np.array([1.0, 1.0, 1.0])
    wall_rgb = np.array([0.78, 0.74, 0.66]) / 0.745 * 0.70   # warm off-white paint, albedo 0.7
    ceil_rgb = white * 0.80
    plank = 0.85 + 0.15 * np.sin(p[..., 0] * 2 * np.pi / 0.18) ** 2
    floor_rgb = np.array([0.55, 0.36, 0.20]) / 0.395 * 0.30   # oak, albedo 0.3
    albedo = np.where((axis == 2)[..., None] & (d[..., 2:] < 0), floor_rgb * plank[..., None],
                      np.where((axis == 2)[..., None], ceil_rgb, wall_rgb))
    img = albedo * (e / math.pi / UNIT_CD_M2)[..., None]
    # The window on the +y wall, with a mullion cross.
    on_far = (axis == 1) & (d[..., 1] > 0)
    in_win = on_far & (np.abs(p[..., 0]) < 1.2) & (p[..., 2] > -0.1) & (p[..., 2] < 1.3)
    mullion = (np.abs(p[..., 0]) < 0.03) | (np.abs(p[..., 2] - 0.6) < 0.03)
    sky_l = 4000.0 * (0.75 + 0.25 * np.clip((p[..., 2] + 0.1) / 1.4, 0, 1))
    window = cct_rgb(6500) * (sky_l / UNIT_CD_M2)[..., None]
    img = np.where((in_win & ~mullion)[..., None], window, img)
    # A round diffuser lamp on the ceiling.
    on_ceil = (axis == 2) & (d[..., 2] > 0)
    lamp = on_ceil & (np.hypot(p[..., 0] - 0.6, p[..., 1] - 0.3) < 0.25)
    img = np.where(lamp[..., None], cct_rgb(3000) * (10_000.0 / UNIT_CD_M2), img)
    return img, {"description": "interior: a room with a daylight window (6500 K) and a warm "
                                "ceiling lamp (3000 K), painted walls, wooden floor"}


MAPS = {"studio": make_studio, "outdoor": make_outdoor, "interior": make_interior}


# --------------------------------------------------------------------------- calibration
def planar_illuminance(img, normals):
    """Illuminance (lux) on planes facing each normal (N, 3), from the map (H, W, 3)."""
    h, w, _ = img.shape
    d, omega = directions(w, h)
    lum = (img @ np.array([0.2126, 0.7152, 0.0722])) * UNIT_CD_M2 * omega  # (H, W)
    d = d.reshape(-1, 3)
    lum = lum.reshape(-1)
    keep = lum > 0
    d, lum = d[keep], lum[keep]
    return np.array([np.sum(lum * np.clip(d @ n, 0, None)) for n in normals])


def calibrated_strength(img):
    """World strength at which a white Lambertian plane facing the brightest direction has
    radiance 0.8 (pixel units): the maps then expose alike under AgX."""
    e = planar_illuminance(img, fibonacci_sphere(128))
    e_max = float(e.max())
    return 0.8 * math.pi / (e_max / UNIT_CD_M2), e_max, float(e.mean())


# --------------------------------------------------------------------------- writing
def to_half(img):
    img = np.asarray(img, dtype=np.float64)
    if img.max() >= 65504:
        raise ValueError("radiance does not fit a half float")
    return np.ascontiguousarray(img.astype(np.float16))


def write_exr(path, img):
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {"RGB": to_half(img)}).write(str(path))


def build(width=1024, height=512):
    out = {}
    for name, fn in MAPS.items():
        img, info = fn(width, height)
        strength, e_max, e_mean = calibrated_strength(img)
        info.update({"file": f"{name}.exr", "strength": round(strength, 6),
                     "illuminance_max_lux": round(e_max, 1),
                     "illuminance_mean_lux": round(e_mean, 1),
                     "units": "1.0 = 10000 cd/m^2 (linear Rec.709)",
                     "size": [width, height]})
        out[name] = (img, info)
    return out


def preview(maps, path, width=512):
    """The maps stacked, exposed by their calibrated strength, Reinhard-tone-mapped, sRGB."""
    rows = []
    for name, (img, info) in maps.items():
        h, w, _ = img.shape
        step = max(1, w // width)
        small = img.reshape(h // step, step, w // step, step, 3).mean(axis=(1, 3))
        x = small * info["strength"] * 2.0
        x = x / (1.0 + x)
        srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
        rows.append((np.clip(srgb, 0, 1) * 255 + 0.5).astype(np.uint8))
    Image.fromarray(np.concatenate(rows, axis=0)).save(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "hdri"))
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--preview", help="also write a tone-mapped PNG of the maps here")
    ap.add_argument("--check", action="store_true",
                    help="rebuild in memory and compare with the files in --out")
    args = ap.parse_args(argv)
    out = Path(args.out)
    maps = build(args.width, args.width // 2)
    if args.check:
        import OpenEXR

        worst = 0.0
        for name, (img, _) in maps.items():
            with OpenEXR.File(str(out / f"{name}.exr")) as f:
                disk = np.asarray(f.channels()["RGB"].pixels, dtype=np.float64)
            ref = to_half(img).astype(np.float64)
            worst = max(worst, float(np.max(np.abs(disk - ref))))
        print(f"max |difference| = {worst}")
        return 0 if worst == 0 else 1
    out.mkdir(parents=True, exist_ok=True)
    meta = {}
    for name, (img, info) in maps.items():
        write_exr(out / f"{name}.exr", img)
        meta[name] = info
        print(f"{name}: {(out / info['file']).stat().st_size / 1e3:.0f} kB, strength "
              f"{info['strength']:.4g}, max illuminance {info['illuminance_max_lux']:.0f} lx")
    # The catalogue also lists the photographed maps (scripts/convert_pmndrs_hdris.py): keep them.
    cat_path = out / "hdri.json"
    cat = json.loads(cat_path.read_text()) if cat_path.is_file() else {}
    cat.update(meta)
    cat_path.write_text(json.dumps(cat, indent=1, sort_keys=True) + "\n")
    if args.preview:
        preview(maps, args.preview)
        print(f"preview: {args.preview}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
