"""The output folder: atomic writes (temporary file beside the target, then ``os.replace``),
what makes a sample complete, clean-up of a crashed run's temporaries, folder checks."""

import errno
import json
import math
import os
import re
import tempfile
from pathlib import Path

from .annotation import json_bytes
from .rules import JobError


def _refuse(name):
    raise ValueError(f"{name} is not a JSON number")


def temp_path(path):
    """A temporary name beside ``path`` (same folder, so os.replace is atomic), ending in
    the same suffix (some writers choose the format from it):
    ``.<stem>.p<pid>.<random>.tmp<suffix>``, so clean-up can tell whose it is by plain string
    matching (``remove_stale_temps``, ``remove_dead_temps``)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.p{os.getpid()}.",
                               suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    return Path(tmp)


def is_temp_of(name, stem):
    """True when the file ``name`` is a temporary of a file whose name starts with
    ``stem + "."`` (plain string matching: no glob, so any characters are safe)."""
    return name.startswith(f".{stem}.") and ".tmp" in name


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


def finish_temp(tmp, path):
    """Give a finished temporary file normal permissions and move it over ``path``."""
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)
    return Path(path)


def _write_then_replace(path, write):
    """Run ``write(tmp)`` on a temporary file beside ``path``, then move it over ``path``; the
    temporary is removed when anything fails."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        write(tmp)
        finish_temp(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path, data):
    """Write the bytes ``data`` to ``path`` through a synced temporary file."""

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())

    return _write_then_replace(path, write)


def atomic_write_json(path, obj):
    """Write ``obj`` as strict JSON (a non-finite number is a ValueError: nothing written)."""
    return atomic_write_bytes(path, json_bytes(obj, where=path))


def atomic_write_with(path, writer):
    """Call ``writer(tmp_path)`` to write a temporary file, then move it over ``path``."""

    def write(tmp):
        writer(str(tmp))
        if not tmp.is_file() or tmp.stat().st_size == 0:
            raise OSError(f"{path}: the writer produced no file")

    return _write_then_replace(path, write)


def file_record(path):
    """{"size": bytes} for an annotation's "files" table."""
    return {"size": Path(path).stat().st_size}


#: errno values of a write that cannot succeed by retrying the next sample.
FATAL_WRITE_ERRNOS = frozenset(getattr(errno, n) for n in ("ENOSPC", "EROFS", "EDQUOT", "EIO",
                                                           "EACCES", "EPERM", "ENAMETOOLONG")
                               if hasattr(errno, n))


class OutputError(JobError):
    """The output folder cannot be written (full, read-only, ...): the run stops."""


def sample_state(out_dir, sid, digest=None):
    """"complete" when ``<sid>.json`` parses, carries ``digest`` as its ``job_digest`` (when
    given) and every file it lists exists with the recorded size; "foreign" when it is a
    complete sample of another job (another digest); else "incomplete". The JSON is written
    last, so a crash at any point leaves the sample incomplete."""
    out_dir = Path(out_dir)
    try:
        ann = json.loads((out_dir / f"{sid}.json").read_text(), parse_constant=_refuse)
        files = ann["files"]
        if not isinstance(files, dict) or f"{sid}.png" not in files:
            return "incomplete"
        for name, rec in files.items():
            p = out_dir / name
            if not p.is_file() or p.stat().st_size != int(rec["size"]):
                return "incomplete"
        if digest is not None and ann.get("job_digest") != digest:
            return "foreign"
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
        return "incomplete"
    return "complete"


def sample_complete(out_dir, sid, digest=None):
    """True when sample ``sid`` is complete (of the job with ``digest``, when given)."""
    return sample_state(out_dir, sid, digest) == "complete"


_WRITER = re.compile(r"\.p(\d+)\.\w+\.tmp")


def temp_names(out_dir):
    """The names of every temporary file in ``out_dir`` (one listing; [] without a folder)."""
    try:
        return [n for n in os.listdir(out_dir) if n.startswith(".") and ".tmp" in n]
    except FileNotFoundError:
        return []


def _pid_alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _stale(name):
    """A temporary is stale when its writer (the pid in its name) is this process or has
    died on this host (a name without a pid: stale)."""
    m = _WRITER.search(name)
    if m is None:
        return True
    pid = int(m.group(1))
    return pid == os.getpid() or not _pid_alive(pid)


def remove_stale_temps(out_dir, stem, names=None):
    """Delete the stale temporaries (``_stale``) of files named ``stem.*`` - a sample id or a
    manifest's stem - that a crashed or failed run left. ``names``: a listing from
    ``temp_names`` (to clean many stems with one listing). Returns the names removed."""
    removed = []
    for name in temp_names(out_dir) if names is None else names:
        if is_temp_of(name, stem) and _stale(name):
            Path(out_dir, name).unlink(missing_ok=True)
            removed.append(name)
    return removed


def probe_writable(out_dir, size=1 << 16):
    """Write, sync and delete a ``size``-byte temporary in ``out_dir``: OutputError when the
    folder cannot take it (full, read-only). Tells a disk problem from a render failure
    when a writer (Blender) reports only that it failed."""
    tmp = None
    try:
        tmp = temp_path(Path(out_dir) / "write-probe")
        with open(tmp, "wb") as fh:
            fh.write(b"\0" * size)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot write ({exc.strerror or exc})") from None
    finally:
        if tmp is not None:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:
                pass


def is_fatal_write_error(exc):
    """True for an OSError that the next sample would hit too (a full or read-only disk)."""
    return isinstance(exc, OSError) and exc.errno in FATAL_WRITE_ERRNOS


def manifest_name(shard):
    i, n = shard
    return "manifest.json" if n == 1 else f"manifest.shard{i}of{n}.json"


def check_output_dir(out_dir, flag="--out"):
    """Validate an output folder path before anything is written; JobError if unusable
    (an empty path is refused: it would mean the current folder)."""
    text = str(out_dir)
    if not text.strip() or any(ord(c) < 32 for c in text):
        raise JobError(f"{flag} {text!r}: expected a folder path")
    out = Path(out_dir)
    try:
        if out.exists() and not out.is_dir():
            raise JobError(f"{flag} {out}: exists and is not a folder")
        parent = out
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise JobError(f"{flag} {out}: {parent} is not a folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise JobError(f"{flag} {out}: {parent} is not writable")
    except OSError as exc:
        raise JobError(f"{flag} {out}: unusable ({exc.strerror or exc})") from None
    return out


def check_manifest_compatible(out_dir, job):
    """Refuse to mix two different jobs in one folder (JobError)."""
    for p in sorted(Path(out_dir).glob("manifest*.json")):
        try:
            old = json.loads(p.read_text(), parse_constant=_refuse)
            digest = old.get("job_digest")
        except (OSError, ValueError, AttributeError, RecursionError):
            continue
        if digest not in (None, job.digest()):
            raise JobError(f"--out {out_dir}: it holds a different job ({p.name} has digest "
                           f"{digest}, this job {job.digest()}); use another folder")


def format_eta(seconds):
    if seconds is None or not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"
