"""The HDR environment maps, without Blender: the shipped ones (``hdri/*.exr`` made by
scripts/make_hdris.py, ``hdri/photo/*.exr`` converted by scripts/convert_pmndrs_hdris.py) with
their catalogue ``hdri/hdri.json`` (file, kind, description, calibrated strength, white
balance), the user's folders of ``.exr`` / ``.hdr`` maps (``<folder>/<stem>`` names), name
lookup, and folders of background images. ``rendering/world.py`` turns a map into a Cycles
world."""

import json
from pathlib import Path

#: The shipped maps and their catalogue, at the extension root.
HDRI_DIR = Path(__file__).resolve().parents[1] / "hdri"


class HdriError(ValueError):
    """An unknown HDRI name or an unreadable map path."""


def hdri_catalogue():
    """{name: info} from hdri/hdri.json (file, description, strength, ...)."""
    p = HDRI_DIR / "hdri.json"
    if not p.is_file():
        return {}
    return json.loads(p.read_text())


def hdri_names():
    """The catalogue names whose map file is installed, sorted."""
    return sorted(n for n, info in hdri_catalogue().items() if (HDRI_DIR / info["file"]).is_file())


def hdri_path(name):
    """(map path, calibrated strength) of a catalogue name, or of an .exr / .hdr file path."""
    cat = hdri_catalogue()
    if name in cat:
        return HDRI_DIR / cat[name]["file"], float(cat[name].get("strength", 1.0))
    p = Path(name)
    if p.suffix.lower() in (".exr", ".hdr") and p.is_file():
        return p, 1.0
    raise HdriError(f"unknown HDRI {name!r}; available: {hdri_names()} (or a path to an .exr/.hdr)")


HDRI_SUFFIXES = (".exr", ".hdr")
BACKDROP_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".exr", ".hdr", ".webp")
KINDS = ("synthetic", "photo", "user")


def user_maps(dirs):
    """{name: path} of the .exr/.hdr files in the folders (not recursive); a name is
    ``<folder name>/<file stem>``. Raises HdriError for a folder that does not exist."""
    out = {}
    for d in dirs:
        d = Path(d).expanduser()
        if not d.is_dir():
            raise HdriError(f"HDRI folder {str(d)!r} does not exist or is not a folder")
        for p in sorted(d.iterdir()):
            if p.suffix.lower() in HDRI_SUFFIXES and p.is_file():
                out[f"{d.name}/{p.stem}"] = p.resolve()
    return out


def full_catalogue(dirs=()):
    """{name: info}: the shipped maps (info from hdri.json, ``path`` added, ``kind``
    synthetic or photo) and the user's in ``dirs`` (``kind`` user, ``path``)."""
    cat = {}
    for name, info in hdri_catalogue().items():
        p = HDRI_DIR / info["file"]
        if p.is_file():
            cat[name] = dict(info, path=p, kind=info.get("kind", "synthetic"))
    for name, p in user_maps(dirs).items():
        cat[name] = {"path": p, "kind": "user", "file": str(p)}
    return cat


def all_names(dirs=()):
    """Every available map name (shipped and in ``dirs``), sorted."""
    return sorted(full_catalogue(dirs))


def kinds(dirs=()):
    """{name: kind} of every available map."""
    return {n: info["kind"] for n, info in full_catalogue(dirs).items()}


def backdrop_images(dirs):
    """Sorted image paths in the folders (not recursive). Raises HdriError for a missing
    folder."""
    out = []
    for d in dirs:
        d = Path(d).expanduser()
        if not d.is_dir():
            raise HdriError(f"background folder {str(d)!r} does not exist or is not a folder")
        out += [p.resolve() for p in sorted(d.iterdir())
                if p.suffix.lower() in BACKDROP_SUFFIXES and p.is_file()]
    return out
