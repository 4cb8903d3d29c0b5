"""Finishing a distributed run: ``verify`` a batch folder and ``merge`` shard folders into one.
No bpy (stdlib PNG decoding).

A folder holds one job: its manifests (``manifest.json`` or ``manifest.shard<i>of<n>.json``)
name the job digest and the sample ids; each sample is ``<id>.json`` (written last) plus the
files it lists with their sizes. ``verify`` checks every sample the manifests name and every
annotation it finds; ``merge`` hard-links (or copies) the complete samples of several folders
of one job into one folder with one manifest.
"""

import json
import os
import shutil
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

MANIFEST_GLOB = "manifest*.json"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


class MixedJobsError(ValueError):
    """Folders or manifests of different jobs; the message names them."""


def _reject_constant(name):
    raise ValueError(f"non-standard JSON number {name}")


def strict_json(path):
    """Parse a JSON file strictly (no NaN/Infinity); ValueError naming the problem."""
    try:
        return json.loads(Path(path).read_bytes().decode("utf-8"),
                          parse_constant=_reject_constant)
    except RecursionError:
        raise ValueError("nested too deeply") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 ({exc.reason})") from None


def png_size(path):
    """Decode a PNG fully (chunk CRCs, IHDR, the zlib stream and its length) -> (W, H).
    ValueError naming what is wrong (truncated, corrupt, wrong length)."""
    data = Path(path).read_bytes()
    if data[:8] != PNG_SIGNATURE:
        raise ValueError("not a PNG (bad signature)")
    pos, ihdr, idat, ended = 8, None, [], False
    while pos < len(data):
        if pos + 8 > len(data):
            raise ValueError("truncated (chunk header)")
        length, ctype = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + length]
        crc = data[pos + 8 + length:pos + 12 + length]
        if len(body) != length or len(crc) != 4:
            raise ValueError(f"truncated ({ctype.decode('latin-1')} chunk)")
        if zlib.crc32(ctype + body) != struct.unpack(">I", crc)[0]:
            raise ValueError(f"corrupt ({ctype.decode('latin-1')} chunk CRC)")
        if ctype == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif ctype == b"IDAT":
            idat.append(body)
        elif ctype == b"IEND":
            ended = True
            break
        pos += 12 + length
    if ihdr is None or not idat:
        raise ValueError("no image header or data")
    if not ended:
        raise ValueError("truncated (no IEND)")
    w, h, depth, colour, _, _, interlace = ihdr
    if colour not in _PNG_CHANNELS or interlace not in (0, 1):
        raise ValueError("unsupported colour type or interlace")
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as exc:
        raise ValueError(f"corrupt image data ({exc})") from None
    if interlace == 0:
        row = (w * _PNG_CHANNELS[colour] * depth + 7) // 8
        if len(raw) != h * (row + 1):
            raise ValueError(f"image data of {len(raw)} bytes, expected {h * (row + 1)}")
    return w, h


@dataclass
class SampleCheck:
    sid: str
    problems: list = field(default_factory=list)
    annotation: dict = None


def check_sample(folder, sid, digest):
    """Every problem of sample ``sid`` in ``folder`` against job ``digest`` (a SampleCheck;
    no problems = complete and consistent)."""
    folder = Path(folder)
    chk = SampleCheck(sid)
    jpath = folder / f"{sid}.json"
    if not jpath.is_file():
        chk.problems.append("missing annotation")
        return chk
    try:
        ann = strict_json(jpath)
    except (OSError, ValueError) as exc:
        chk.problems.append(f"annotation is not valid JSON ({exc})")
        return chk
    if not isinstance(ann, dict):
        chk.problems.append("annotation is not a JSON object")
        return chk
    chk.annotation = ann
    if ann.get("id") != sid:
        chk.problems.append(f"annotation id {ann.get('id')!r} does not match its file name")
    if ann.get("job_digest") != digest:
        chk.problems.append(f"from another job (digest {ann.get('job_digest')!r}, this job "
                            f"{digest})")
    files = ann.get("files")
    if not isinstance(files, dict) or f"{sid}.png" not in files:
        chk.problems.append("annotation lists no image")
        return chk
    for name, rec in files.items():
        p = folder / name
        if Path(name).name != name:
            chk.problems.append(f"{name}: not a plain file name")
            continue
        if not p.is_file():
            chk.problems.append(f"{name}: missing")
            continue
        size = rec.get("size") if isinstance(rec, dict) else None
        if p.stat().st_size != size:
            chk.problems.append(f"{name}: {p.stat().st_size} bytes, annotation says {size}")
    png = folder / f"{sid}.png"
    if png.is_file():
        try:
            wh = png_size(png)
        except (OSError, ValueError) as exc:
            chk.problems.append(f"{sid}.png: {exc}")
        else:
            if list(wh) != ann.get("image_size"):
                chk.problems.append(f"{sid}.png is {wh[0]}x{wh[1]}, annotation says "
                                    f"{ann.get('image_size')}")
    return chk


def read_manifests(folder):
    """{file name: manifest dict} of a folder; ValueError for an unreadable one."""
    out = {}
    for p in sorted(Path(folder).glob(MANIFEST_GLOB)):
        try:
            m = strict_json(p)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{p}: not valid JSON ({exc})") from None
        if not isinstance(m, dict) or not isinstance(m.get("job_digest"), str) \
                or not isinstance(m.get("samples"), list):
            raise ValueError(f"{p}: not a batch manifest (no job_digest or samples)")
        out[p.name] = m
    return out


def job_of(folders):
    """The one job digest of the manifests of ``folders`` -> (digest, {folder: manifests}).
    MixedJobsError when they hold different jobs, ValueError when a folder has no manifest."""
    found = {}
    for f in folders:
        f = Path(f)
        if not f.is_dir():
            raise ValueError(f"{f}: not a folder")
        ms = read_manifests(f)
        if not ms:
            raise ValueError(f"{f}: no manifest*.json (not a batch folder)")
        found[f] = ms
    digests = {}
    for f, ms in found.items():
        for name, m in ms.items():
            digests.setdefault(m["job_digest"], []).append(str(f / name))
    if len(digests) > 1:
        listing = "; ".join(f"{d}: {', '.join(v)}" for d, v in sorted(digests.items()))
        raise MixedJobsError(f"different jobs ({listing}); refusing to mix them")
    return next(iter(digests)), found


@dataclass
class Report:
    folder: Path
    digest: str
    expected: int = 0
    complete: int = 0
    problems: list = field(default_factory=list)

    @property
    def ok(self):
        return not self.problems

    def summary(self):
        head = (f"{self.folder}: job {self.digest}: {self.complete}/{self.expected} samples "
                f"complete, {len(self.problems)} problem(s)")
        return "\n".join([head] + [f"  {p}" for p in self.problems])


def _unit(ann):
    """(sample index, frame or None) of an annotation; None without an index."""
    if not isinstance(ann, dict) or ann.get("index") is None:
        return None
    sequence = ann.get("sequence")
    frame = sequence.get("frame") if isinstance(sequence, dict) else None
    return (ann["index"], frame)


def verify(folder):
    """Check a batch folder -> Report. MixedJobsError / ValueError when it is not one job's
    batch folder."""
    folder = Path(folder)
    digest, found = job_of([folder])
    ms = found[folder]
    rep = Report(folder, digest)
    listed = {}
    for name, m in ms.items():
        for sid in m["samples"]:
            if not isinstance(sid, str):
                rep.problems.append(f"{name}: sample id {sid!r} is not a string")
                continue
            if sid in listed:
                rep.problems.append(f"{sid}: listed twice ({listed[sid]}, {name})")
            listed.setdefault(sid, name)
    rep.expected = len(listed)
    seen = {}  # (sample index, frame) -> id: one job's index renders one sample (frame)
    for sid in sorted(listed):
        chk = check_sample(folder, sid, digest)
        rep.problems += [f"{sid}: {p}" for p in chk.problems]
        if not chk.problems:
            rep.complete += 1
        unit = _unit(chk.annotation)
        if unit is not None and not chk.problems:
            if unit in seen:
                rep.problems.append(f"{sid}: duplicate of {seen[unit]} (same sample index "
                                    f"{unit[0]}{'' if unit[1] is None else f', frame {unit[1]}'})")
            seen.setdefault(unit, sid)
    for p in sorted(folder.glob("*.json")):
        sid = p.stem
        if p.name.startswith("manifest") or sid in listed:
            continue
        try:
            ann = strict_json(p)
            other = ann.get("job_digest") if isinstance(ann, dict) else None
        except (OSError, ValueError):
            other = None
        what = "from another job" if other not in (None, digest) else "not in any manifest"
        rep.problems.append(f"{sid}: sample {what} (digest {other!r})")
    for p in sorted(folder.iterdir()):
        if p.name.startswith(".") and (".tmp" in p.name or ".claim" in p.name):
            rep.problems.append(f"{p.name}: stray temporary or claim file")
    for name, m in ms.items():
        if m.get("status") != "complete":
            rep.problems.append(f"{name}: status {m.get('status')!r}")
    return rep


def _place(src, dst):
    """Hard-link ``src`` to ``dst`` (copy across file systems), atomically."""
    tmp = dst.with_name(f".{dst.name}.merge.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copy2(src, tmp)
    os.replace(tmp, dst)


def merge(out_dir, sources, log=print):
    """Combine the complete samples of ``sources`` (folders of one job) into ``out_dir`` with
    one ``manifest.json``. Returns (manifest dict, number of samples placed).

    MixedJobsError (nothing written) when the sources, or ``out_dir`` itself, hold different
    jobs; ValueError for a source that is not a batch folder."""
    out = Path(out_dir)
    sources = [Path(s) for s in sources]
    if not sources:
        raise ValueError("merge: no source folder given")
    if any(s.resolve() == out.resolve() for s in sources):
        raise ValueError(f"merge: {out} is also a source")
    targets = sources + ([out] if out.is_dir() and read_manifests(out) else [])
    digest, found = job_of(targets)
    if out.exists() and not out.is_dir():
        raise ValueError(f"merge: {out} exists and is not a folder")
    plan, listed, base = {}, set(), None
    for s in sources:
        for name, m in found[s].items():
            base = base or m
            listed.update(x for x in m["samples"] if isinstance(x, str))
        for sid in sorted({x for m in found[s].values() for x in m["samples"]
                           if isinstance(x, str)}):
            if sid in plan:
                continue
            chk = check_sample(s, sid, digest)
            if not chk.problems:
                plan[sid] = (s, chk.annotation)
    out.mkdir(parents=True, exist_ok=True)
    placed = 0
    for sid, (src, ann) in sorted(plan.items()):
        if not check_sample(out, sid, digest).problems:
            continue
        for name in ann["files"]:
            if name != f"{sid}.json":
                _place(src / name, out / name)
        _place(src / f"{sid}.json", out / f"{sid}.json")  # last: makes the sample complete
        placed += 1
    have = [sid for sid in sorted(listed) if not check_sample(out, sid, digest).problems]
    manifest = dict(base)
    manifest.update(status="complete" if len(have) == len(listed) else "incomplete",
                    shard=[0, 1], samples=sorted(listed),
                    merged_from=[str(s) for s in sources],
                    stats={"planned": len(listed), "present": len(have), "placed": placed})
    data = (json.dumps(manifest, indent=1, allow_nan=False) + "\n").encode()
    tmp = out / ".manifest.json.merge.tmp"
    tmp.write_bytes(data)
    os.replace(tmp, out / "manifest.json")
    for p in out.glob("manifest.shard*of*.json"):  # the merged manifest replaces them
        p.unlink()
    log(f"merge: {placed} sample(s) placed, {len(have)}/{len(listed)} complete -> {out}")
    return manifest, placed
