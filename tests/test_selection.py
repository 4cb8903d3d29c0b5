"""Which samples a run renders (``nimble_addon.dataset.selection``): a shard or ``--only`` ids,
less the units a folder already holds complete; another job's samples are refused."""

import json

import pytest

from nimble_addon import dataset as ds
from nimble_addon.dataset.selection import selected_indices, units_to_render


def test_shard_or_only_ids():
    job = ds.parse_job({"samples": 10})
    assert selected_indices(job, (1, 3)) == ds.shard_indices(job.indices(), (1, 3))
    ids = [ds.sample_id(job, 7), ds.sample_id(job, 2)]
    assert selected_indices(job, (1, 3), only=ids) == [2, 7]
    with pytest.raises(ds.JobError, match="--only.*nope"):
        selected_indices(job, (0, 1), only=["nope"])


def _complete(out, sid, digest):
    (out / f"{sid}.png").write_bytes(b"png")
    (out / f"{sid}.json").write_text(json.dumps({"job_digest": digest,
                                                 "files": {f"{sid}.png": {"size": 3}}}))


def test_complete_units_are_skipped_and_foreign_ones_refused(tmp_path):
    units = [(i, None, f"{i:06d}") for i in range(3)]
    assert units_to_render(tmp_path / "missing", "d1", units) == units
    _complete(tmp_path, "000001", "d1")
    assert units_to_render(tmp_path, "d1", units) == [units[0], units[2]]
    assert units_to_render(tmp_path, "d1", units, force=True) == units
    _complete(tmp_path, "000002", "other")
    with pytest.raises(ds.JobError, match="different job.*000002"):
        units_to_render(tmp_path, "d1", units)
    assert units_to_render(tmp_path, "d1", units, force=True) == units
