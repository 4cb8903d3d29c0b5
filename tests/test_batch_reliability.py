"""The batch CLI under faults, on the toy model at 64 x 64 with 1 Cycles sample: another
job's samples in the folder, ``--model``, a full disk, and kill -9 at random moments followed
by a resume (nothing lost, re-rendered, corrupted or left behind)."""

import json
import os
import random
import signal
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from nimble_addon import dataset as ds
from render_support import RUN_CLI, _env, run_blender

JOB = {"samples": 2, "seed": 1, "preset": "preview", "resolution": [64, 64],
       "cycles_samples": 1}


def _write_job(path, **kw):
    path.write_text(json.dumps(dict(JOB, **kw)))
    return path


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


FOLDER_CODE = r"""
import errno, os
from nimble_hand.rendering import batch
def run(*args):
    return ext.cli_main(["batch", *map(str, args)])
def listing():
    return sorted(os.listdir(OUT))
def digests():
    return sorted({json.load(open(os.path.join(OUT, n)))["job_digest"]
                   for n in os.listdir(OUT) if n[0].isdigit() and n.endswith(".json")})
r = {}
r["a"] = run("--job", JOB_A, "--out", OUT)
r["a_digests"] = digests()
os.remove(os.path.join(OUT, "manifest.json"))
before = {n: os.stat(os.path.join(OUT, n)).st_mtime_ns for n in listing()}
r["b_no_manifest"] = run("--job", JOB_B, "--out", OUT)
open(os.path.join(OUT, "manifest.json"), "w").write('{"job_dig')
r["b_corrupt_manifest"] = run("--job", JOB_B, "--out", OUT)
os.remove(os.path.join(OUT, "manifest.json"))
r["unchanged"] = all(os.stat(os.path.join(OUT, n)).st_mtime_ns == t for n, t in before.items())
r["b_force"] = run("--job", JOB_B, "--out", OUT, "--force")
r["b_digests"] = digests()
r["b_again"] = run("--job", JOB_B, "--out", OUT)
r["model_flag_missing"] = run("--job", JOB_B, "--out", OUT + "_m", "--model", MISSING)
r["m_exists"] = os.path.exists(OUT + "_m")
r["job_model_missing"] = run("--job", JOB_M, "--out", OUT + "_m", "--dry-run")
r["model_flag_replaces"] = run("--job", JOB_M, "--out", OUT + "_m", "--dry-run", "--model", MODEL)

# A full disk at the second sample's PNG: the run stops at once (exit 2), the folder stays
# resumable and the resume completes it.
calls = {"png": 0, "render": 0}
save, render = batch._save_png, batch.BatchRenderer._render_sample
def full_disk(scene, path):
    calls["png"] += 1
    if calls["png"] == 2:
        open(path, "wb").write(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")
    return save(scene, path)
def counted(self, index, frame=None):
    calls["render"] += 1
    return render(self, index, frame)
batch._save_png, batch.BatchRenderer._render_sample = full_disk, counted
from nimble_hand.nimble_addon import dataset as ds
temps, make_temp = [], ds.folder.temp_path
def recorded_temp(path):
    tmp = make_temp(path)
    temps.append(tmp.name)
    return tmp
ds.folder.temp_path = ds.temp_path = recorded_temp
r["full"] = run("--job", JOB_C, "--out", OUT_C)
r["full_calls"] = dict(calls)
r["full_listing"] = sorted(os.listdir(OUT_C))
r["full_manifest"] = json.load(open(os.path.join(OUT_C, "manifest.json")))["status"]
batch._save_png = save
r["resume"] = run("--job", JOB_C, "--out", OUT_C)
r["resume_calls"] = dict(calls)
r["resume_listing"] = sorted(os.listdir(OUT_C))
r["temps"] = temps
print(json.dumps(r))
"""


@pytest.fixture(scope="module")
def folder_run(toy_official_folder, tmp_path_factory):
    d = tmp_path_factory.mktemp("rel")
    model = str(toy_official_folder)
    jobs = {"JOB_A": _write_job(d / "a.json", model=model),
            "JOB_B": _write_job(d / "b.json", model=model, seed=2),
            "JOB_C": _write_job(d / "c.json", model=model, samples=4, seed=3,
                                id_prefix="c-", passes=["amodal"])}
    jobs["JOB_M"] = _write_job(d / "m.json", model=str(d / "no_model"))
    names = {k: str(v) for k, v in jobs.items()}
    names.update(OUT=str(d / "out"), OUT_C=str(d / "out_c"), MISSING=str(d / "no_model"),
                 MODEL=model)
    code = "".join(f"{k} = {v!r}\n" for k, v in names.items()) + FOLDER_CODE
    res, data = run_blender(code)
    assert data is not None, res.stdout[-3000:] + res.stderr[-3000:]
    return d, data, res.stderr, jobs


def test_another_jobs_samples_are_never_taken_as_done(folder_run):
    d, r, err, jobs = folder_run
    assert r["a"] == 0
    # Without a manifest, or with a corrupt one, the other job's samples are recognized by
    # their own digest: refused (exit 2), nothing touched.
    assert r["b_no_manifest"] == 2 and r["b_corrupt_manifest"] == 2 and r["unchanged"]
    assert "holds sample(s) of a different job" in err
    # --force replaces them; then the folder is B's and complete.
    assert r["b_force"] == 0 and r["b_again"] == 0
    b = ds.load_job(jobs["JOB_B"])
    assert r["a_digests"] != r["b_digests"] == [b.digest()]
    for sid in b.sample_ids():
        ann = json.loads((d / "out" / f"{sid}.json").read_text())
        assert ann["seed"] == ds.sample_seed(b.seed, ann["index"])


def test_batch_model_flag_replaces_the_jobs_model(folder_run):
    _, r, err, _ = folder_run
    assert r["model_flag_missing"] == 2 and not r["m_exists"]
    assert "no_model" in err
    # A job naming a missing model renders with --model naming a good one.
    assert r["job_model_missing"] == 2 and r["model_flag_replaces"] == 0


def test_a_full_disk_stops_the_run_at_once_and_it_resumes(folder_run):
    d, r, err, jobs = folder_run
    assert r["full"] == 2, err[-3000:]
    assert "No space left on device" in err and "resumable" in err
    # Sample 0 done, sample 1 failed writing, samples 2 and 3 never started.
    assert r["full_calls"] == {"png": 2, "render": 2}
    assert r["full_listing"] == ["c-000000.hands.png", "c-000000.json", "c-000000.masks.exr",
                                 "c-000000.png", "manifest.json"]
    assert r["full_manifest"] == "incomplete"
    assert r["resume"] == 0 and r["resume_calls"]["render"] == 2 + 3
    job = ds.load_job(jobs["JOB_C"])
    assert all(ds.sample_complete(d / "out_c", s, job.digest()) for s in job.sample_ids())
    assert not [n for n in r["resume_listing"] if n.startswith(".")]
    # Every temporary (the amodal pass's per-tissue renders too) is named after its sample
    # or the manifest, so clean-up by plain string matching finds it.
    stems = job.sample_ids() + ["manifest"]
    assert len(r["temps"]) > 3 * 4
    assert all(any(ds.is_temp_of(n, s) for s in stems) for n in r["temps"]), r["temps"]
    assert any(".masks.muscle." in n for n in r["temps"])


# --------------------------------------------------------------------------- kill -9
KILL_JOB = {"samples": 5, "seed": 4, "preset": "preview", "resolution": [64, 64],
            "cycles_samples": 1, "passes": ["depth", "amodal"], "id_prefix": "k-"}


def _start(job, out):
    return subprocess.Popen([sys.executable, str(RUN_CLI), "batch", "--job", str(job), "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env=_env(), start_new_session=True)


def _kill_at_random_moment(job, out, rng, max_wait=60.0):
    """Start the batch, wait for its first write, then kill -9 it after a random delay;
    returns the delay (None when the run finished first)."""
    proc = _start(job, out)
    t0 = time.monotonic()
    while not (out.is_dir() and any(out.iterdir())) and proc.poll() is None \
            and time.monotonic() - t0 < max_wait:
        time.sleep(0.02)
    delay = rng.uniform(0.0, 4.0)
    time.sleep(delay)
    finished = proc.poll() is not None
    if not finished:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    return None if finished else delay


def _complete_samples(out, job):
    return {s: (out / f"{s}.json").stat().st_mtime_ns for s in job.sample_ids()
            if ds.sample_complete(out, s, job.digest())}


def test_kill_9_at_random_moments_then_resume_loses_nothing(toy_official_folder, tmp_path):
    import OpenEXR

    seed = int(os.environ.get("NIMBLE_FAULT_SEED", random.randrange(1 << 30)))
    rng = random.Random(seed)
    job_path = tmp_path / "job.json"
    job_path.write_text(json.dumps(dict(KILL_JOB, model=str(toy_official_folder))))
    job = ds.load_job(job_path)
    out = tmp_path / "out"
    kills, rerendered = [], []
    for _ in range(3):
        before = _complete_samples(out, job) if out.is_dir() else {}
        kills.append(_kill_at_random_moment(job_path, out, rng))
        after = _complete_samples(out, job)
        rerendered += [s for s, t in before.items() if after.get(s) != t]
    before = _complete_samples(out, job)
    res = subprocess.run([sys.executable, str(RUN_CLI), "batch", "--job", str(job_path),
                          "--out", str(out)], capture_output=True, text=True, env=_env())
    where = f"seed {seed}, kills after {kills} s: {res.stdout[-1500:]}{res.stderr[-1500:]}"
    assert res.returncode == 0, where
    after = _complete_samples(out, job)
    rerendered += [s for s, t in before.items() if after.get(s) != t]
    lost = [s for s in job.sample_ids() if s not in after]
    files = (".png", ".json", ".exr", ".masks.exr", ".hands.png")
    expected = {"manifest.json"} | {f"{s}{ext}" for s in job.sample_ids() for ext in files}
    stray = sorted(set(os.listdir(out)) - expected)
    corrupted = []
    for s in job.sample_ids():
        ann = json.loads((out / f"{s}.json").read_text())
        drawn = ds.draw_sample(job, ann["index"], ["interior", "outdoor", "studio"])
        ok = _png_size(out / f"{s}.png") == (64, 64) and ann["seed"] == drawn["seed"] \
            and np.allclose(ann["theta"], drawn["theta"])
        for exr in (f"{s}.exr", f"{s}.masks.exr"):
            try:
                with OpenEXR.File(str(out / exr)) as f:
                    ok = ok and len(f.channels()) > 0
            except Exception:  # noqa: BLE001 - any failure to read is a corrupted file
                ok = False
        if not ok:
            corrupted.append(s)
    assert (lost, rerendered, corrupted, stray) == ([], [], [], []), where
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
