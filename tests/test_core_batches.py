"""Large batches: ``forward`` in chunks gives the same hands as one pass and keeps its
working memory bounded; textures keep theirs bounded whatever the batch (tracemalloc counts
numpy's buffers). Speed is measured by benchmarks/bench_core.py, not here."""

import tracemalloc

import numpy as np
import pytest

import nimble_addon


@pytest.fixture(scope="module")
def model(toy_official_folder):
    return nimble_addon.load_model(toy_official_folder)


def traced_peak(fn):
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_chunks_give_the_same_hands(model, dtype):
    rng = np.random.default_rng(0)
    args = dict(theta=rng.normal(size=(37, 30)), beta=rng.normal(size=(37, 20)),
                root_rotation=rng.normal(size=(37, 3)), translation=rng.normal(size=(37, 3)))
    whole = model.forward(**args, dtype=dtype, chunk=64)
    tol = 1e-4 if dtype == np.float32 else 1e-9  # BLAS sums in a batch-dependent order
    for chunk in (1, 5, 16):
        part = model.forward(**args, dtype=dtype, chunk=chunk)
        np.testing.assert_allclose(part.vertices, whole.vertices, rtol=0, atol=tol)
        np.testing.assert_allclose(part.joints, whole.joints, rtol=0, atol=tol)
        np.testing.assert_allclose(part.rest_joints, whole.rest_joints, rtol=0, atol=tol)


def test_float32_is_within_a_thousandth_of_a_millimetre_of_float64(model):
    rng = np.random.default_rng(1)
    args = dict(theta=rng.normal(size=(8, 30)) * 1.5, beta=rng.normal(size=(8, 20)),
                root_rotation=rng.normal(size=(8, 3)), translation=rng.normal(size=(8, 3)) * 50)
    a = model.forward(**args)
    b = model.forward(**args, dtype=np.float64)
    assert a.vertices.dtype == np.float32 and b.vertices.dtype == np.float64
    assert np.abs(a.vertices - b.vertices).max() < 1e-3
    assert np.abs(a.joints - b.joints).max() < 1e-3


def test_forward_working_memory_does_not_grow_with_the_batch(model):
    rng = np.random.default_rng(2)
    theta = rng.normal(size=(256, 30))
    model.forward(theta=theta[:1])  # compiled arrays built outside the measurement

    def working(b):
        out, peak = traced_peak(lambda: model.forward(theta=theta[:b], chunk=16))
        return peak - out.vertices.nbytes - out.joints.nbytes * 2 - out.pose_aa.nbytes

    small, large = working(16), working(256)
    assert large < 2.0 * small + 2**20, (small, large)


def test_textures_working_memory_does_not_grow_with_the_batch():
    rng = np.random.default_rng(3)
    space = nimble_addon.TextureSpace(
        mean=rng.random((256, 256, 3)).astype(np.float32),
        basis=(rng.normal(size=(10, 64, 64, 3)) * 0.05).astype(np.float32), std=np.ones(10))
    alpha = rng.normal(size=(24, 10))

    def working(b):
        maps, peak = traced_peak(lambda: space.evaluate(alpha[:b]))
        return peak - maps.nbytes

    small, large = working(2), working(24)
    assert large < 2.0 * small + 2**20, (small, large)


def test_bad_chunk_and_dtype_are_refused(model):
    with pytest.raises(ValueError, match="chunk"):
        model.forward(chunk=0)
    with pytest.raises(ValueError, match="dtype"):
        model.forward(dtype=np.int32)
