"""Per-sample claims: several worker processes (on one machine or many, sharing one output
folder) split a job's samples without rendering any twice. No bpy.

A claim on sample ``sid`` is the file ``<out>/.<sid>.claim``, created with an exclusive create
(``O_CREAT | O_EXCL``, atomic on local file systems and on NFS v3+). It records the owner's
host, boot id, pid (with the process start time, so a reused pid is not taken for the owner),
the time it was taken and a random token. The owner renews it (its modification time) before
each render and deletes it when the sample is written.

A claim whose owner is gone is taken over:

- on the same host (same boot id), at once when its process no longer exists;
- after a reboot of that host (another boot id), at once;
- from another host, when it was not renewed for ``lease_seconds`` (the only signal there).

Take-over renames the stale claim aside and checks that what it moved is the claim it judged
stale (else it puts it back), so two workers that see the same stale claim cannot both win,
and a fresh claim is never deleted. An owner checks its claim (``Claim.held``) before writing a
sample's annotation, which makes a sample complete; a worker that lost its claim skips it.
"""

import glob
import json
import os
import secrets
import socket
import time
from pathlib import Path

#: Default lease: a claim from another host not renewed for this long is taken over.
LEASE_SECONDS = 3600.0
#: A claim file that is empty or unreadable (its writer died between create and write, or is
#: writing it right now) is stale after this long.
PARTIAL_GRACE_SECONDS = 60.0
CLAIM_SUFFIX = ".claim"


def claim_path(out_dir, name):
    """The claim file of sample (or manifest) ``name`` in ``out_dir``."""
    return Path(out_dir) / f".{name}{CLAIM_SUFFIX}"


def boot_id():
    """This boot of this machine ("" where the system does not say)."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def process_start(pid):
    """The start time of process ``pid`` in clock ticks since boot (Linux), "" elsewhere or
    when it does not exist."""
    try:
        stat = Path(f"/proc/{int(pid)}/stat").read_text()
    except (OSError, ValueError):
        return ""
    # Field 22; the command name (field 2) may hold spaces, so count after its ')'.
    return stat.rpartition(")")[2].split()[19]


def pid_alive(pid, start=""):
    """Whether process ``pid`` exists (and, when ``start`` is given and the system reports
    start times, is the process that started then)."""
    try:
        pid = int(pid)
        if pid <= 0:
            return False
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, owned by someone else
    except (OverflowError, ValueError, TypeError):
        return False
    if start:
        now = process_start(pid)
        return not now or now == start
    return True


def owner_record():
    """The identity written into a claim: host, boot id, pid, process start, time, token."""
    pid = os.getpid()
    return {"host": socket.gethostname(), "boot_id": boot_id(), "pid": pid,
            "pid_start": process_start(pid), "started": time.time(),
            "token": secrets.token_hex(16)}


class Claim:
    """A held claim. ``renew()`` before long work, ``held()`` before committing its result,
    ``release()`` when done (or use it as a context manager)."""

    def __init__(self, path, record):
        self.path = Path(path)
        self.record = record
        self.token = record["token"]

    def held(self):
        """True while the claim file is still this claim."""
        rec = read_claim(self.path)
        return rec is not None and rec.get("token") == self.token

    def renew(self):
        """Refresh the lease; returns False (and does nothing) if the claim was taken over."""
        if not self.held():
            return False
        try:
            os.utime(self.path)
        except OSError:
            return False
        return True

    def release(self):
        """Delete the claim file if it is still this claim."""
        if self.held():
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


def read_claim(path):
    """The record of a claim file, or None if it is missing, empty or not a claim."""
    try:
        rec = json.loads(Path(path).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return rec if isinstance(rec, dict) and isinstance(rec.get("token"), str) else None


def is_stale(record, mtime, now=None, lease_seconds=LEASE_SECONDS, me=None):
    """Whether a claim (its record, or None if unreadable, and its file's mtime) may be taken
    over by the worker ``me`` (an ``owner_record``)."""
    now = time.time() if now is None else now
    me = me or owner_record()
    age = now - mtime
    if record is None:
        return age > PARTIAL_GRACE_SECONDS
    if record.get("host") == me["host"]:
        if record.get("boot_id", "") != me["boot_id"]:
            return True  # that host rebooted since: its processes are gone
        return not pid_alive(record.get("pid", -1), record.get("pid_start", ""))
    return age > lease_seconds


def _create(path, record):
    fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    try:
        os.write(fd, json.dumps(record).encode())
    finally:
        os.close(fd)
    return Claim(path, record)


def try_claim(out_dir, name, lease_seconds=LEASE_SECONDS):
    """Claim ``name`` in ``out_dir``: a Claim, or None when another live worker holds it."""
    path = claim_path(out_dir, name)
    me = owner_record()
    for _ in range(3):
        try:
            return _create(path, dict(me, token=secrets.token_hex(16)))
        except FileExistsError:
            pass
        try:
            mtime = path.stat().st_mtime
        except FileNotFoundError:
            continue  # released meanwhile: try again
        record = read_claim(path)
        if not is_stale(record, mtime, lease_seconds=lease_seconds, me=me):
            return None
        if not _remove_stale(path, record):
            return None
    return None


def _remove_stale(path, record):
    """Move the stale claim ``record`` at ``path`` aside and delete it; True if done. If what
    was moved is another claim (taken meanwhile), put it back and return False."""
    aside = path.with_name(f"{path.name}.stale.{secrets.token_hex(8)}")
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return True  # someone else removed it: the create may now succeed
    moved = read_claim(aside)
    same = (moved is None and record is None) or (
        moved is not None and record is not None and moved.get("token") == record.get("token"))
    if not same:
        try:
            os.link(aside, path)  # put the live claim back (fails if a third one exists)
        except OSError:
            pass
        aside.unlink(missing_ok=True)
        return False
    aside.unlink(missing_ok=True)
    return True


def remove_if_stale(out_dir, name, lease_seconds=LEASE_SECONDS):
    """Delete the claim on ``name`` if its owner is gone (a worker killed after finishing
    the sample, before releasing it), and stale take-over leftovers of ``name``."""
    path = claim_path(out_dir, name)
    try:
        mtime = path.stat().st_mtime
    except FileNotFoundError:
        pass
    else:
        record = read_claim(path)
        if is_stale(record, mtime, lease_seconds=lease_seconds):
            _remove_stale(path, record)
    now = time.time()
    for aside in Path(out_dir).glob(f"{glob.escape(path.name)}.stale.*"):
        try:
            if now - aside.stat().st_mtime > PARTIAL_GRACE_SECONDS:
                aside.unlink()
        except FileNotFoundError:
            pass


def claim_blocking(out_dir, name, timeout=60.0, poll=0.05, lease_seconds=LEASE_SECONDS):
    """Wait (at most ``timeout`` seconds) for a claim on ``name``; TimeoutError otherwise.
    For short critical sections such as writing a shared manifest."""
    deadline = time.monotonic() + timeout
    while True:
        c = try_claim(out_dir, name, lease_seconds=lease_seconds)
        if c is not None:
            return c
        if time.monotonic() > deadline:
            raise TimeoutError(f"{claim_path(out_dir, name)}: held by another worker for "
                               f"more than {timeout:.0f} s")
        time.sleep(poll)


def stray_claims(out_dir):
    """Claim files in ``out_dir`` (a finished run leaves none)."""
    return sorted(p for p in Path(out_dir).glob(f".*{CLAIM_SUFFIX}*"))
