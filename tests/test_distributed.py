"""The bpy-free parts of distributed runs: per-sample claims (exclusive, taken over from dead
workers, never from live ones, one winner under races), ``--shard auto`` from Slurm and
Kubernetes environments, and ``verify`` / ``merge`` on synthetic batch folders."""

import json
import os
import re
import struct
import subprocess
import sys
import textwrap
import time
import zlib
from pathlib import Path

import pytest

from nimble_addon.distributed import claims, shards
from nimble_addon.distributed import verify as dverify

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------- claims
def _py(code, *args):
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_a_claim_is_exclusive_and_released(tmp_path):
    c = claims.try_claim(tmp_path, "000001")
    assert c is not None and c.held()
    rec = json.loads(claims.claim_path(tmp_path, "000001").read_text())
    assert {"host", "boot_id", "pid", "started", "token"} <= set(rec)
    assert rec["pid"] == os.getpid()
    assert claims.try_claim(tmp_path, "000001") is None  # held by a live process (this one)
    assert claims.try_claim(tmp_path, "000002") is not None
    assert c.renew()
    c.release()
    assert not claims.claim_path(tmp_path, "000001").exists()
    assert claims.try_claim(tmp_path, "000001") is not None


def test_a_dead_workers_claim_is_taken_over_at_once_on_the_same_host(tmp_path):
    res = _py("""
        import os, sys
        from nimble_addon.distributed import claims
        c = claims.try_claim(sys.argv[1], "000007")
        print(c.token, flush=True)
        os._exit(0)  # dies holding the claim
    """, tmp_path)
    assert res.returncode == 0, res.stderr
    dead_token = res.stdout.strip()
    assert json.loads(claims.claim_path(tmp_path, "000007").read_text())["token"] == dead_token
    c = claims.try_claim(tmp_path, "000007")
    assert c is not None and c.token != dead_token and c.held()


def _foreign_claim(path, host="elsewhere", age=0.0, **kw):
    rec = dict(host=host, boot_id="x", pid=1, pid_start="1", started=time.time() - age,
               token="f" * 32, **kw)
    path.write_text(json.dumps(rec))
    t = time.time() - age
    os.utime(path, (t, t))


def test_another_hosts_claim_is_taken_over_only_after_its_lease(tmp_path):
    p = claims.claim_path(tmp_path, "a")
    _foreign_claim(p, age=10.0)
    assert claims.try_claim(tmp_path, "a", lease_seconds=3600) is None
    assert claims.try_claim(tmp_path, "a", lease_seconds=5) is not None


def test_a_rebooted_hosts_claim_and_an_old_empty_claim_are_stale(tmp_path):
    import socket

    p = claims.claim_path(tmp_path, "b")
    _foreign_claim(p, host=socket.gethostname())  # same host, another boot id
    assert claims.try_claim(tmp_path, "b") is not None
    q = claims.claim_path(tmp_path, "c")
    q.write_bytes(b"")  # a writer died between create and write, or is writing right now
    assert claims.try_claim(tmp_path, "c") is None
    old = time.time() - 2 * claims.PARTIAL_GRACE_SECONDS
    os.utime(q, (old, old))
    assert claims.try_claim(tmp_path, "c") is not None


def test_a_taken_over_claim_is_known_lost_by_its_old_owner(tmp_path):
    c = claims.try_claim(tmp_path, "d")
    p = claims.claim_path(tmp_path, "d")
    p.unlink()
    _foreign_claim(p)  # someone else's claim now
    assert not c.held() and not c.renew()
    c.release()
    assert p.exists()  # release never deletes another worker's claim


RACE = """
    import sys, time
    from nimble_addon.distributed import claims
    out, start = sys.argv[1], float(sys.argv[2])
    while time.time() < start:
        time.sleep(0.001)
    won = [n for n in ["s%02d" % i for i in range(30)] if claims.try_claim(out, n)]
    print(" ".join(won))
"""


def _race(folder, n=4):
    start = time.time() + 1.5
    procs = [subprocess.Popen([sys.executable, "-c", textwrap.dedent(RACE), str(folder),
                               str(start)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
             for _ in range(n)]
    return [p.communicate(timeout=120)[0].split() for p in procs]


def test_concurrent_workers_claim_each_name_once(tmp_path):
    wins = _race(tmp_path)
    flat = [w for ws in wins for w in ws]
    assert sorted(flat) == sorted(set(flat)) == ["s%02d" % i for i in range(30)]


def test_concurrent_take_over_of_stale_claims_has_one_winner(tmp_path):
    for i in range(30):
        _foreign_claim(claims.claim_path(tmp_path, "s%02d" % i), age=2 * claims.LEASE_SECONDS)
    wins = _race(tmp_path)
    flat = [w for ws in wins for w in ws]
    assert sorted(flat) == sorted(set(flat)) == ["s%02d" % i for i in range(30)]
    assert not list(tmp_path.glob("*.stale.*"))


# --------------------------------------------------------------------------- shards
@pytest.mark.parametrize("env, expected", [
    ({"SLURM_ARRAY_TASK_ID": "3", "SLURM_ARRAY_TASK_COUNT": "4"}, (3, 4)),
    ({"SLURM_ARRAY_TASK_ID": "5", "SLURM_ARRAY_TASK_MIN": "1", "SLURM_ARRAY_TASK_MAX": "9",
      "SLURM_ARRAY_TASK_STEP": "2", "SLURM_ARRAY_TASK_COUNT": "5"}, (2, 5)),
    ({"SLURM_ARRAY_TASK_ID": "10", "SLURM_ARRAY_TASK_MIN": "10",
      "SLURM_ARRAY_TASK_MAX": "12"}, (0, 3)),
    ({"JOB_COMPLETION_INDEX": "2", "NIMBLE_SHARD_COUNT": "3"}, (2, 3)),
    ({"JOB_COMPLETION_INDEX": "0", "JOB_COMPLETIONS": "8"}, (0, 8)),
])
def test_shard_auto_reads_slurm_and_kubernetes(env, expected):
    assert shards.parse_shard("auto", env=env) == expected


@pytest.mark.parametrize("env, words", [
    ({}, "not in a Slurm job array"),
    ({"SLURM_ARRAY_TASK_ID": "1"}, "SLURM_ARRAY_TASK_COUNT"),
    ({"SLURM_ARRAY_TASK_ID": "4", "SLURM_ARRAY_TASK_COUNT": "4"}, "outside"),
    ({"SLURM_ARRAY_TASK_ID": "2", "SLURM_ARRAY_TASK_MIN": "1", "SLURM_ARRAY_TASK_MAX": "9",
      "SLURM_ARRAY_TASK_COUNT": "3"}, "contradicts"),
    ({"SLURM_ARRAY_TASK_ID": "2", "SLURM_ARRAY_TASK_MIN": "1", "SLURM_ARRAY_TASK_MAX": "9",
      "SLURM_ARRAY_TASK_STEP": "2"}, "not in the array"),
    ({"SLURM_ARRAY_TASK_ID": "x", "SLURM_ARRAY_TASK_COUNT": "4"}, "not a non-negative"),
    ({"JOB_COMPLETION_INDEX": "1"}, "NIMBLE_SHARD_COUNT"),
    ({"JOB_COMPLETION_INDEX": "1", "NIMBLE_SHARD_COUNT": "2", "JOB_COMPLETIONS": "3"},
     "disagree"),
    ({"JOB_COMPLETION_INDEX": "3", "NIMBLE_SHARD_COUNT": "3"}, "outside"),
    ({"JOB_COMPLETION_INDEX": "0", "NIMBLE_SHARD_COUNT": "1", "SLURM_ARRAY_TASK_ID": "0",
      "SLURM_ARRAY_TASK_COUNT": "1"}, "both"),
])
def test_shard_auto_errors_name_the_problem(env, words):
    with pytest.raises(shards.ShardError, match=words):
        shards.parse_shard("auto", env=env)


def test_shards_partition_and_chunks():
    idx = list(range(10, 21))
    parts = [shards.shard_indices(idx, (i, 3)) for i in range(3)]
    assert sorted(x for p in parts for x in p) == idx
    assert shards.chunks(idx, 4) == [idx[:4], idx[4:8], idx[8:]]
    for bad in ("1/1", "x", "-1/2", "1/0", "9" * 20 + "/1"):
        with pytest.raises(shards.ShardError):
            shards.parse_shard(bad)


# --------------------------------------------------------------------------- verify, merge
def _png(w, h):
    raw = b"".join(b"\x00" + bytes(3 * w) for _ in range(h))

    def chunk(t, body):
        return struct.pack(">I", len(body)) + t + body + struct.pack(">I", zlib.crc32(t + body))

    return (dverify.PNG_SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def _folder(path, digest, ids, status="complete", name="manifest.json", size=(16, 8)):
    path.mkdir(parents=True, exist_ok=True)
    for sid in ids:
        png = path / f"{sid}.png"
        png.write_bytes(_png(*size))
        ann = {"id": sid, "index": int(re.search(r"\d{6}", sid).group()), "job_digest": digest,
               "image_size": list(size), "files": {png.name: {"size": png.stat().st_size}}}
        (path / f"{sid}.json").write_text(json.dumps(ann))
    (path / name).write_text(json.dumps({"format": "nimble-dataset", "job_digest": digest,
                                         "job": {"samples": len(ids)}, "status": status,
                                         "shard": [0, 1], "samples": ids}))
    return path


IDS = ["000000", "000001", "000002", "000003"]


def test_png_decoder_reads_sizes_and_rejects_damage(tmp_path):
    p = tmp_path / "a.png"
    p.write_bytes(_png(5, 3))
    assert dverify.png_size(p) == (5, 3)
    data = _png(5, 3)
    for bad in (data[:-20], data[:40], b"GIF89a" + data[6:],
                data[:50] + bytes([data[50] ^ 1]) + data[51:]):
        p.write_bytes(bad)
        with pytest.raises(ValueError):
            dverify.png_size(p)


def test_verify_passes_a_good_folder_and_lists_every_problem(tmp_path):
    good = _folder(tmp_path / "good", "d1", IDS)
    assert dverify.verify(good).ok and dverify.verify(good).complete == 4
    bad = _folder(tmp_path / "bad", "d1", IDS)
    png = bad / "000000.png"
    png.write_bytes(png.read_bytes()[:-30])  # truncated PNG
    (bad / "000001.json").unlink()  # missing annotation
    ann = json.loads((bad / "000002.json").read_text())
    (bad / "000002.json").write_text(json.dumps(dict(ann, job_digest="d2")))  # other job
    _folder(tmp_path / "other", "d2", ["000009"])
    for f in (tmp_path / "other").glob("000009.*"):
        f.rename(bad / f.name)  # a sample of another job, in no manifest
    (bad / "000003.json").write_text((bad / "000003.json").read_text()[:-1] + ', "x": NaN}')
    rep = dverify.verify(bad)
    text = rep.summary()
    assert not rep.ok and rep.complete == 0
    assert "000000: 000000.png" in text and "truncated" in text
    assert "000001: missing annotation" in text
    assert "000002: from another job" in text
    assert "000009: sample from another job" in text
    assert "000003: annotation is not valid JSON" in text


def test_verify_flags_duplicates_and_stray_claims(tmp_path):
    f = _folder(tmp_path / "f", "d1", IDS[:2])
    _folder(tmp_path / "f", "d1", ["x000000"], name="manifest.shard1of2.json")  # index 0 again
    (f / ".000001.claim").write_text("{}")
    text = dverify.verify(f).summary()
    assert "duplicate of 000000" in text and ".000001.claim" in text
    frames = _folder(tmp_path / "seq", "d1", ["000000_f0000", "000000_f0001"])
    for k, sid in enumerate(["000000_f0000", "000000_f0001"]):
        ann = json.loads((frames / f"{sid}.json").read_text())
        ann["sequence"] = {"frame": k}
        (frames / f"{sid}.json").write_text(json.dumps(ann))
    assert dverify.verify(frames).ok  # frames of one sequence sample are not duplicates


def test_merge_combines_shards_and_refuses_mixed_jobs(tmp_path):
    a = _folder(tmp_path / "a", "d1", IDS[0::2], name="manifest.shard0of2.json")
    b = _folder(tmp_path / "b", "d1", IDS[1::2], name="manifest.shard1of2.json")
    out = tmp_path / "merged"
    m, placed = dverify.merge(out, [a, b], log=lambda s: None)
    assert placed == 4 and m["status"] == "complete" and m["samples"] == IDS
    assert dverify.verify(out).ok
    assert os.path.samefile(out / "000001.png", b / "000001.png")  # hard-linked
    c = _folder(tmp_path / "c", "d2", ["000004"])
    fresh = tmp_path / "fresh"
    with pytest.raises(dverify.MixedJobsError, match="d1.*d2"):
        dverify.merge(fresh, [a, c], log=lambda s: None)
    assert not fresh.exists()
    with pytest.raises(dverify.MixedJobsError):
        dverify.merge(out, [c], log=lambda s: None)  # the target holds another job
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{s}.{e}" for s in IDS for e in ("png", "json")] + ["manifest.json"])


def test_a_claim_left_by_a_dead_worker_after_its_sample_is_removed(tmp_path):
    res = _py("""
        import os, sys
        from nimble_addon.distributed import claims
        claims.try_claim(sys.argv[1], "000003")
        os._exit(0)
    """, tmp_path)
    assert res.returncode == 0, res.stderr
    live = claims.try_claim(tmp_path, "000004")
    claims.remove_if_stale(tmp_path, "000003")
    claims.remove_if_stale(tmp_path, "000004")
    assert not claims.claim_path(tmp_path, "000003").exists()
    assert live.held()  # a live worker's claim stays
