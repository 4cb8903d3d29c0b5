"""Which samples a run renders (no bpy): those of a shard or of ``--only`` ids, and of them
the units (a still, or a sequence frame) that a batch folder does not yet hold complete."""

from pathlib import Path

from .folder import sample_state
from .jobs import sample_id
from .rules import JobError
from .sampling import shard_indices


def selected_indices(job, shard, only=None):
    """The sample indices of ``shard`` (i, N), or those of the sample ids ``only`` (sorted by
    id). JobError names the ids that are not the job's."""
    if not only:
        return shard_indices(job.indices(), shard)
    wanted = set(only)
    known = {sample_id(job, i): i for i in job.indices()}
    bad = sorted(w for w in wanted if w not in known)
    if bad:
        raise JobError(f"--only: not sample ids of this job: {bad}")
    return [known[w] for w in sorted(wanted)]


def units_to_render(out, digest, units, force=False):
    """The (index, frame, id) units of ``units`` that folder ``out`` does not hold complete
    for the job ``digest`` (all of them with ``force``). JobError when the folder holds
    another job's samples, unless ``force`` (they are then rendered again)."""
    out = Path(out)
    states = {uid: ("incomplete" if not out.is_dir() else sample_state(out, uid, digest))
              for _, _, uid in units}
    foreign = [uid for uid, st in states.items() if st == "foreign"]
    if foreign and not force:
        raise JobError(f"--out {out}: holds sample(s) of a different job "
                       f"({', '.join(foreign[:5])}{' ...' if len(foreign) > 5 else ''}: "
                       f"another job digest than {digest}); use another folder, or --force "
                       "to replace them")
    return [u for u in units if force or states[u[2]] != "complete"]
