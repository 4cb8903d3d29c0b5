"""Progress reporting for long operators: the window manager's progress indicator (the
cursor / status bar) when there is a window, and a line with an ETA on stdout headless."""

import sys
import time
from contextlib import contextmanager

import bpy


class Progress:
    """``with Progress(context, "Exporting") as p: p(done, total, what)``."""

    def __init__(self, context, title):
        self.wm = getattr(context, "window_manager", None)
        self.has_window = getattr(context, "window", None) is not None
        self.title = title
        self.t0 = time.perf_counter()
        self.total = None
        self.last_print = 0.0

    def __enter__(self):
        return self

    def __call__(self, done, total, what=""):
        if self.has_window and self.wm is not None:
            if self.total != total:
                if self.total is not None:
                    self.wm.progress_end()
                self.wm.progress_begin(0, max(1, total))
                self.total = total
            self.wm.progress_update(done)
            return
        self.total = total
        now = time.perf_counter()
        if done < total and now - self.last_print < 1.0:
            return
        self.last_print = now
        print(progress_line(self.title, done, total, now - self.t0, what), file=sys.stdout,
              flush=True)

    def __exit__(self, *exc):
        if self.has_window and self.wm is not None and self.total is not None:
            self.wm.progress_end()
        return False


def progress_line(title, done, total, elapsed, what=""):
    """'<title>: 3/10 (30%) <what>, 2.1 s elapsed, ETA 4.9 s'."""
    frac = done / total if total else 1.0
    eta = elapsed / frac - elapsed if frac > 0 else float("nan")
    tail = f" {what}" if what else ""
    return (f"{title}: {done}/{total} ({100 * frac:.0f}%){tail}, {elapsed:.1f} s elapsed, "
            f"ETA {eta:.1f} s")


@contextmanager
def frame_progress(progress, frame_start, frame_end):
    """Report ``progress`` from the frame changes of a bake (a frame_change_post handler for
    the duration of the block)."""
    total = max(1, frame_end - frame_start + 1)

    def handler(scene, *_args):
        progress(min(total, max(0, scene.frame_current - frame_start + 1)), total, "frames")

    bpy.app.handlers.frame_change_post.append(handler)
    try:
        yield
    finally:
        if handler in bpy.app.handlers.frame_change_post:
            bpy.app.handlers.frame_change_post.remove(handler)
