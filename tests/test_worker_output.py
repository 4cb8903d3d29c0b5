"""Worker processes share their parent's stdout: ``rendering/run_cli.py`` makes each printed
line one write (``nimble_addon.distributed.workers.whole_line_output``), so lines of
concurrent workers never land inside one another, also when Python runs unbuffered
(``PYTHONUNBUFFERED``, ``python -u``); the parent's report of what they rendered. No bpy."""

import json
import os
import re
import subprocess
import sys

from nimble_addon.distributed.workers import workers_report
from render_support import ROOT

LINES = 5000
# One "worker": the CLI's stream set-up, then many progress-like lines, half not flushed
# at once; it ends as a 4.x worker does (os._exit after flushing).
WORKER = f"""
import io, json, os, sys
sys.path.insert(0, {str(ROOT)!r})
from nimble_addon.distributed.workers import whole_line_output
unbuffered = isinstance(sys.stdout.buffer, io.FileIO)
whole_line_output()
for i in range({LINES}):
    print(f"[{{i}}/{LINES}] {{sys.argv[1]}}:", "%.2f s" % (i / 7), "(Cycles)", flush=i % 2 == 0)
print(json.dumps({{"unbuffered_before": unbuffered,
                  "line_buffering": sys.stdout.line_buffering,
                  "buffered": isinstance(sys.stdout.buffer, io.BufferedWriter)}}))
sys.stdout.flush()
os._exit(0)
"""


def test_concurrent_workers_lines_stay_whole():
    r, w = os.pipe()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, name], stdout=w, env=env)
             for name in ("A", "B")]
    os.close(w)
    chunks = []
    with os.fdopen(r, "rb") as f:
        while chunk := f.read(65536):
            chunks.append(chunk)
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    text = b"".join(chunks).decode()
    lines = text.splitlines()
    reports = [json.loads(ln) for ln in lines if ln.startswith("{")]
    assert reports == [{"unbuffered_before": True, "line_buffering": True,
                        "buffered": True}] * 2
    progress = [ln for ln in lines if not ln.startswith("{")]
    pattern = re.compile(r"\[(\d+)/%d\] ([AB]): [\d.]+ s \(Cycles\)" % LINES)
    whole = [pattern.fullmatch(ln) for ln in progress]
    assert all(whole), [ln for ln, m in zip(progress, whole) if not m][:3]
    for name in "AB":  # every line of each, in its order
        assert [int(m[1]) for m in whole if m[2] == name] == list(range(LINES))


def test_workers_report_reads_what_the_folder_holds():
    ids = [f"{i:06d}" for i in range(30)]
    done = set(ids[:25])
    assert workers_report(ids[:3], set(), set(ids[:3])) == \
        "complete: rendered 3 sample(s) [000000, 000001, 000002], 0 complete before, 0 missing"
    report = workers_report(ids, {"000000"}, done)  # the workers stopped early
    assert report.startswith("incomplete: rendered 24 sample(s) [000001, ")
    assert report.count(", 0000") == 19 and "000020, ..." in report  # 20 named, then "..."
    assert report.endswith("], 1 complete before, 5 missing (first 000025)")
