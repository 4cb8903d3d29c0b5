"""One layout for Blender's multilayer EXR files on every Blender version (uses OpenEXR).

Blender 5 writes one part per pass, named ``<layer>.<pass>`` (``ViewLayer.Material Index``,
channels ``ViewLayer.Material Index.X``); Blender 4.x writes a single part with every
channel and its own pass names (``ViewLayer.IndexMA.X``, ``ViewLayer.IndexOB.X``).
``to_pass_parts`` rewrites the second form as the first, so datasets are the same whichever
Blender rendered them."""

from pathlib import Path

#: Blender 4.x pass names -> Blender 5's
PASS_NAMES = {"IndexMA": "Material Index", "IndexOB": "Object Index"}


def pass_parts(channel_names):
    """{part name: {old channel name: new channel name}} grouping ``<layer>.<pass>.<c>``
    channels by layer and pass (4.x pass names renamed). Channels without a layer and pass
    stay in a part of their own name."""
    parts = {}
    for name in channel_names:
        bits = name.split(".")
        if len(bits) >= 3:
            layer, pass_name, comp = bits[0], ".".join(bits[1:-1]), bits[-1]
            pass_name = PASS_NAMES.get(pass_name, pass_name)
            part = f"{layer}.{pass_name}"
            parts.setdefault(part, {})[name] = f"{part}.{comp}"
        else:
            parts.setdefault(name, {})[name] = name
    return parts


def to_pass_parts(path):
    """Rewrite a single-part multilayer EXR (Blender 4.x) in place as one part per pass
    (Blender 5). Returns True if the file was rewritten, False if it already had parts."""
    import OpenEXR

    path = Path(path)
    with OpenEXR.File(str(path), separate_channels=True) as f:
        if len(f.parts) != 1:
            return False
        part = f.parts[0]
        groups = pass_parts(part.channels.keys())
        if len(groups) <= 1:
            return False
        header = {k: v for k, v in part.header.items()
                  if k in ("compression", "type", "lineOrder", "pixelAspectRatio",
                           "screenWindowCenter", "screenWindowWidth")}
        out = [OpenEXR.Part(dict(header), {new: part.channels[old].pixels
                                           for old, new in sorted(chans.items())}, name)
               for name, chans in groups.items()]
    tmp = path.with_name(path.name + ".tmp")
    OpenEXR.File(out).write(str(tmp))
    tmp.replace(path)
    return True
