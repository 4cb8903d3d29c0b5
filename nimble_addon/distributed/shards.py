"""Shards of a job: ``--shard i/N`` and ``--shard auto`` (the index and count of a Slurm job
array or a Kubernetes Indexed Job, read from the environment). No bpy.

Slurm sets ``SLURM_ARRAY_TASK_ID`` with ``SLURM_ARRAY_TASK_MIN``/``MAX``/``STEP`` and
``SLURM_ARRAY_TASK_COUNT`` for ``sbatch --array=MIN-MAX[:STEP]``; the shard index is the task's
position in that range. Kubernetes sets ``JOB_COMPLETION_INDEX`` in the pods of an Indexed Job;
the count is not in the pod's environment, so the manifest passes it as ``NIMBLE_SHARD_COUNT``
(or ``JOB_COMPLETIONS``), equal to the Job's ``completions``.
"""

import os


class ShardError(ValueError):
    """A shard specification or its environment is invalid; the message names the problem."""


SLURM_VARS = ("SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT", "SLURM_ARRAY_TASK_MIN",
              "SLURM_ARRAY_TASK_MAX", "SLURM_ARRAY_TASK_STEP")
KUBERNETES_VARS = ("JOB_COMPLETION_INDEX", "NIMBLE_SHARD_COUNT", "JOB_COMPLETIONS")
_MAX_COUNT = 10_000_000


def _int_var(env, name):
    text = env.get(name)
    if text is None:
        return None
    text = text.strip()
    if not text.isdigit() or len(text) > 9:
        raise ShardError(f"--shard auto: {name}={env.get(name)!r} is not a non-negative "
                         "integer")
    return int(text)


def _slurm(env):
    task = _int_var(env, "SLURM_ARRAY_TASK_ID")
    count = _int_var(env, "SLURM_ARRAY_TASK_COUNT")
    lo = _int_var(env, "SLURM_ARRAY_TASK_MIN")
    hi = _int_var(env, "SLURM_ARRAY_TASK_MAX")
    step = _int_var(env, "SLURM_ARRAY_TASK_STEP")
    step = 1 if step is None else step
    if step < 1:
        raise ShardError("--shard auto: SLURM_ARRAY_TASK_STEP must be at least 1")
    if lo is not None and hi is not None:
        if hi < lo:
            raise ShardError(f"--shard auto: SLURM_ARRAY_TASK_MAX={hi} is below "
                             f"SLURM_ARRAY_TASK_MIN={lo}")
        n = (hi - lo) // step + 1
        if count is not None and count != n:
            # A list such as --array=1,5,9 gives MIN/MAX/COUNT but no regular range.
            raise ShardError(f"--shard auto: SLURM_ARRAY_TASK_COUNT={count} contradicts "
                             f"MIN={lo}, MAX={hi}, STEP={step} ({n} tasks); use an array "
                             "range MIN-MAX[:STEP], or --shard i/N")
        if not lo <= task <= hi or (task - lo) % step:
            raise ShardError(f"--shard auto: SLURM_ARRAY_TASK_ID={task} is not in the array "
                             f"{lo}-{hi}:{step}")
        return (task - lo) // step, n
    if count is None:
        raise ShardError("--shard auto: SLURM_ARRAY_TASK_ID is set but neither "
                         "SLURM_ARRAY_TASK_COUNT nor SLURM_ARRAY_TASK_MIN/MAX")
    base = 0 if lo is None else lo
    if not base <= task < base + count:
        raise ShardError(f"--shard auto: SLURM_ARRAY_TASK_ID={task} is outside 0.."
                         f"{count - 1} (SLURM_ARRAY_TASK_COUNT={count})")
    return task - base, count


def _kubernetes(env):
    index = _int_var(env, "JOB_COMPLETION_INDEX")
    counts = {k: _int_var(env, k) for k in ("NIMBLE_SHARD_COUNT", "JOB_COMPLETIONS")}
    given = {k: v for k, v in counts.items() if v is not None}
    if not given:
        raise ShardError("--shard auto: JOB_COMPLETION_INDEX is set but the shard count is "
                         "not: set NIMBLE_SHARD_COUNT (the Job's completions) in the pod")
    if len(set(given.values())) > 1:
        raise ShardError(f"--shard auto: NIMBLE_SHARD_COUNT={counts['NIMBLE_SHARD_COUNT']} "
                         f"and JOB_COMPLETIONS={counts['JOB_COMPLETIONS']} disagree")
    n = next(iter(given.values()))
    if not 0 <= index < n:
        raise ShardError(f"--shard auto: JOB_COMPLETION_INDEX={index} is outside 0..{n - 1}")
    return index, n


def shard_from_environment(env=None):
    """(i, N) of this task of a Slurm job array or Kubernetes Indexed Job. ShardError when
    neither is there, when both are, or when the variables are missing or contradictory."""
    env = os.environ if env is None else env
    in_slurm = env.get("SLURM_ARRAY_TASK_ID") is not None
    in_k8s = env.get("JOB_COMPLETION_INDEX") is not None
    if in_slurm and in_k8s:
        raise ShardError("--shard auto: both SLURM_ARRAY_TASK_ID and JOB_COMPLETION_INDEX "
                         "are set; give --shard i/N")
    if in_slurm:
        shard = _slurm(env)
    elif in_k8s:
        shard = _kubernetes(env)
    else:
        raise ShardError("--shard auto: not in a Slurm job array (SLURM_ARRAY_TASK_ID) nor a "
                         "Kubernetes Indexed Job (JOB_COMPLETION_INDEX); give --shard i/N")
    if shard[1] > _MAX_COUNT:
        raise ShardError(f"--shard auto: {shard[1]} shards is more than {_MAX_COUNT}")
    return shard


def parse_shard(text, env=None):
    """"i/N" (0 <= i < N) or "auto" -> (i, N). Raises ShardError."""
    if str(text).strip() == "auto":
        return shard_from_environment(env)
    try:
        i_s, n_s = str(text).split("/")
        if len(i_s) > 9 or len(n_s) > 9:
            raise ValueError
        i, n = int(i_s), int(n_s)
    except ValueError:
        raise ShardError(f"--shard: expected i/N such as 0/4, or auto, got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ShardError(f"--shard: expected 0 <= i < N, got {text!r}")
    return i, n


def shard_indices(indices, shard):
    """The indices of shard (i, N): every N-th from the i-th (round robin, so shards stay
    balanced when a job is extended)."""
    i, n = shard
    return list(indices)[i::n]


def chunks(indices, size):
    """Consecutive runs of at most ``size`` indices (a task each)."""
    if size < 1:
        raise ValueError("chunk size must be at least 1")
    indices = list(indices)
    return [indices[k:k + size] for k in range(0, len(indices), size)]
