"""Batches beyond one process, end to end on the toy model (4 samples, 64², 2 Cycles samples):
two identical processes into one folder, ``--workers``, a local Ray cluster, ``--shard auto``
under simulated Slurm and Kubernetes environments, devices, and ``verify``/``merge``."""

import json
import os
import re
import shutil
import subprocess
import sys

import pytest

from nimble_addon import dataset as ds
from render_support import ROOT, RUN_CLI, _env, run_cli

JOB = {"samples": 4, "seed": 5, "preset": "preview", "resolution": [64, 64],
       "cycles_samples": 2}
IDS = ["000000", "000001", "000002", "000003"]
TIMING = ("render_seconds",)
RENDERED = re.compile(r"^\[\d+/\d+\] (\S+): [\d.]+ s \(Cycles", re.M)
#: The parent's report of ``--workers``/``--gpus``, read from the folder.
WORKERS_REPORT = re.compile(r"^\S+: (complete|incomplete): rendered (\d+) sample\(s\) "
                            r"\[([^\]]*)\], (\d+) complete before, (\d+) missing", re.M)


def rendered_ids(*stdouts):
    return sorted(sid for s in stdouts for sid in RENDERED.findall(s))


def annotations(folder):
    out = {}
    for sid in IDS:
        a = json.loads((folder / f"{sid}.json").read_text())
        for k in TIMING:
            a.pop(k)
        a["files"] = sorted(a["files"])
        out[sid] = a
    return out


def assert_same(a, b, where=""):
    """Equal structure, strings, integers and booleans; floats within 1e-6 relative. Ray's
    workers run numpy's BLAS on one thread (OMP_NUM_THREADS=1), which reorders sums: 1e-16
    in metres, up to ~1e-9 relative in pixel boxes."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert sorted(a) == sorted(b), where
        for k in a:
            assert_same(a[k], b[k], f"{where}/{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{k}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, (int, float)) and isinstance(b, (int, float)), where
        assert abs(a - b) <= 1e-6 * max(1.0, abs(a)), (where, a, b)
    else:
        assert a == b and type(a) is type(b), (where, a, b)


def assert_no_leftovers(folder):
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]


@pytest.fixture(scope="module")
def job_file(toy_official_folder, tmp_path_factory):
    p = tmp_path_factory.mktemp("cluster_job") / "job.json"
    p.write_text(json.dumps(dict(JOB, model=str(toy_official_folder))))
    return p


@pytest.fixture(scope="module")
def single(job_file, tmp_path_factory):
    """The reference: one process renders the job."""
    out = tmp_path_factory.mktemp("single") / "ds"
    res = run_cli("batch", "--job", job_file, "--out", out, "--device", "cpu")
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert rendered_ids(res.stdout) == IDS
    return out


def _popen(*args, env=None):
    return subprocess.Popen(["nice", "-n", "5", sys.executable, str(RUN_CLI), *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env or _env())


def test_two_identical_processes_render_each_sample_once(job_file, single, tmp_path):
    out = tmp_path / "ds"
    procs = [_popen("batch", "--job", job_file, "--out", out, "--threads", "1")
             for _ in range(2)]
    results = [p.communicate(timeout=900) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [r[1][-2000:] for r in results]
    assert rendered_ids(*(r[0] for r in results)) == IDS  # each once, between the two
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "complete" and m["samples"] == IDS
    assert annotations(out) == annotations(single)
    assert_no_leftovers(out)


def test_workers_share_one_folder(job_file, single, tmp_path):
    out = tmp_path / "ds"
    res = run_cli("batch", "--job", job_file, "--out", out, "--workers", "2",
                  "--only", "000001", "000002", timeout=900)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "worker 1" in res.stdout and "exit codes [0, 0]" in res.stdout
    # The workers' own lines (each once between them: whole lines, however they interleave)
    # and the parent's report from the folder agree.
    assert rendered_ids(res.stdout) == ["000001", "000002"]
    assert WORKERS_REPORT.findall(res.stdout) == [
        ("complete", "2", "000001, 000002", "0", "0")]
    for sid in ("000001", "000002"):
        assert json.loads((out / f"{sid}.json").read_text())["keypoints_2d"] == \
            json.loads((single / f"{sid}.json").read_text())["keypoints_2d"]
    assert_no_leftovers(out)
    # Again on the finished folder: nothing to render, and the report says so.
    again = run_cli("batch", "--job", job_file, "--out", out, "--workers", "2",
                    "--only", "000001", "000002", timeout=900)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-2000:]
    assert rendered_ids(again.stdout) == []
    assert WORKERS_REPORT.findall(again.stdout) == [("complete", "0", "", "2", "0")]


def _have_ray():
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def test_ray_cluster_equals_one_process(job_file, single, tmp_path):
    if not _have_ray():
        pytest.skip("ray is not installed (scripts/setup_venv.sh --cluster could not install "
                    "requirements-cluster.txt here)")
    out = tmp_path / "ray"
    env = _env()
    env["RAY_DISABLE_USAGE_STATS"] = "1"
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    res = subprocess.run(["nice", "-n", "5", sys.executable, str(ROOT / "scripts" / "ray_batch.py"),
                          "--job", str(job_file), "--out", str(out), "--local-cpus", "2",
                          "--chunk", "1", "--retries", "1", "--device", "cpu"],
                         capture_output=True, text=True, timeout=900, env=env)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert sorted(summary["rendered"]) == IDS  # every sample rendered, none twice
    assert summary["tasks"] == 4 and not summary["errors"]
    assert "ETA" in res.stdout
    assert len(summary["worker_pids"]) <= 2
    # Set-up once per worker process: a worker's later tasks reuse its scene.
    assert summary["setup_seconds"].count(0.0) >= 4 - len(summary["worker_pids"])
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "complete" and m["samples"] == IDS
    assert m["job_digest"] == json.loads((single / "manifest.json").read_text())["job_digest"]
    assert_same(annotations(out), annotations(single))
    for sid in IDS:
        assert ds.sample_complete(out, sid)
    assert_no_leftovers(out)
    assert run_cli("verify", "--out", out).returncode == 0


@pytest.mark.parametrize("env, expected", [
    ({"SLURM_ARRAY_TASK_ID": "2", "SLURM_ARRAY_TASK_MIN": "1", "SLURM_ARRAY_TASK_MAX": "2",
      "SLURM_ARRAY_TASK_COUNT": "2"}, ["000001", "000003"]),
    ({"JOB_COMPLETION_INDEX": "0", "NIMBLE_SHARD_COUNT": "3"}, ["000000", "000003"]),
])
def test_shard_auto_renders_the_array_tasks_subset(job_file, tmp_path, env, expected):
    full = dict(_env(), **env)
    p = _popen("batch", "--job", job_file, "--out", tmp_path / "o", "--shard", "auto",
               "--dry-run", env=full)
    stdout, stderr = p.communicate(timeout=600)
    assert p.returncode == 0, stderr[-2000:]
    ids = [json.loads(ln)["id"] for ln in stdout.splitlines() if ln.startswith("{")]
    assert ids == expected


def test_bad_shard_environment_and_unavailable_devices_exit_2(job_file, tmp_path):
    env = {k: v for k, v in _env().items() if not k.startswith(("SLURM_", "JOB_COMPLETION"))}
    p = _popen("batch", "--job", job_file, "--out", tmp_path / "a", "--shard", "auto", env=env)
    _, stderr = p.communicate(timeout=600)
    assert p.returncode == 2 and "Slurm" in stderr and "Kubernetes" in stderr
    res = run_cli("batch", "--job", job_file, "--out", tmp_path / "b", "--device", "optix")
    assert res.returncode == 2 and "no OPTIX device" in res.stderr
    res = run_cli("batch", "--job", job_file, "--out", tmp_path / "c", "--gpus", "all",
                  "--device", "cpu")
    assert res.returncode == 2 and "--gpus" in res.stderr
    res = run_cli("render", "--out", tmp_path / "d.png", "--device", "hip", "--model",
                  json.loads(job_file.read_text())["model"])
    assert res.returncode == 2 and "no HIP device" in res.stderr
    assert not any((tmp_path / n).exists() for n in ("a", "b", "c", "d.png"))


def test_verify_and_merge_commands(single, tmp_path):
    res = run_cli("verify", "--out", single)
    assert res.returncode == 0 and "4/4 samples complete, 0 problem(s)" in res.stdout
    bad = tmp_path / "bad"
    shutil.copytree(single, bad)
    png = bad / "000002.png"
    png.write_bytes(png.read_bytes()[:100])
    (bad / "000003.json").unlink()
    res = run_cli("verify", "--out", bad)
    assert res.returncode == 1
    assert "000002: 000002.png" in res.stdout and "000003: missing annotation" in res.stdout
    other = tmp_path / "other"
    shutil.copytree(single, other)
    m = json.loads((other / "manifest.json").read_text())
    (other / "manifest.json").write_text(json.dumps(dict(m, job_digest="0" * 16)))
    res = run_cli("merge", "--out", tmp_path / "merged", single, other)
    assert res.returncode == 2 and "different jobs" in res.stderr
    assert not (tmp_path / "merged").exists()
    res = run_cli("merge", "--out", tmp_path / "merged", single)
    assert res.returncode == 0 and run_cli("verify", "--out", tmp_path / "merged").returncode == 0
    assert os.path.samefile(tmp_path / "merged" / "000000.png", single / "000000.png")


GPUS_CODE = r"""
from nimble_hand.rendering import devices, workers
devices.available = lambda: {"optix": ["GPU A", "GPU B"], "cuda": ["GPU A", "GPU B"]}
calls = []
def fake_run(argv, envs, log=print):
    calls.append({"argv": argv, "envs": envs})
    return [0] * len(envs)
workers.run_workers = fake_run
rc_all = ext.cli_main(["batch", "--job", JOB, "--out", OUT, "--gpus", "all"])
rc_one = ext.cli_main(["batch", "--job", JOB, "--out", OUT, "--gpus", "1", "--device", "cuda"])
rc_bad = ext.cli_main(["batch", "--job", JOB, "--out", OUT, "--gpus", "2"])
print(json.dumps({"rc": [rc_all, rc_one, rc_bad], "calls": calls}))
"""


def test_gpus_start_one_worker_per_gpu_seeing_only_it(job_file, tmp_path):
    """With two (simulated) GPUs: one worker each, device visibility per process."""
    from render_support import run_blender

    res, data = run_blender(f"JOB = {str(job_file)!r}\nOUT = {str(tmp_path / 'o')!r}\n"
                            + GPUS_CODE)
    assert data is not None, res.stdout[-2000:] + res.stderr[-2000:]
    assert data["rc"] == [0, 0, 2]
    first, second = data["calls"]
    assert first["envs"] == [{"CUDA_VISIBLE_DEVICES": "0"}, {"CUDA_VISIBLE_DEVICES": "1"}]
    assert first["argv"][first["argv"].index("--device") + 1] == "optix"
    assert second["envs"] == [{"CUDA_VISIBLE_DEVICES": "1"}]
    assert second["argv"][second["argv"].index("--device") + 1] == "cuda"
    assert "this machine has 2 OPTIX device(s)" in res.stderr
    assert not (tmp_path / "o").exists()
