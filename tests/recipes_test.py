"""The seeded module recipes draw what the written-out loop draws, number for number."""
import numpy as np
import pytest

from symmotor.recipes import empty_module, random_modules, random_pair


def _loop(n, seed, fd_scale, id_scale):
    rng = np.random.default_rng(seed)
    mods = [empty_module(2, 2, name=str(i)) for i in range(n)]
    for m in mods:
        m.fd.W = fd_scale * rng.standard_normal(m.fd.W.shape)
        if id_scale:
            m.id.W = id_scale * rng.standard_normal(m.id.W.shape)
    return mods


@pytest.mark.parametrize("n,seed,fd_scale,id_scale", [
    (2, 0, 0.05, 0.01), (2, 3, 0.5, 0.01), (1, 1, 0.5, 0.01), (2, 0, 1.0, 0.02),
    (2, 2, 0.5, 0.0)])
def test_random_modules_are_the_loop(n, seed, fd_scale, id_scale):
    for a, b in zip(random_modules(n, seed=seed, fd_scale=fd_scale, id_scale=id_scale),
                    _loop(n, seed, fd_scale, id_scale)):
        assert (a.fd.name, a.id.name) == (b.fd.name, b.id.name)
        np.testing.assert_array_equal(a.fd.W, b.fd.W)
        np.testing.assert_array_equal(a.id.W, b.id.W)


def test_twins_copy_the_first_module():
    first = _loop(1, 0, 0.05, 0.01)[0]
    for m in random_modules(2, same=True):
        np.testing.assert_array_equal(m.fd.W, first.fd.W)
        np.testing.assert_array_equal(m.id.W, first.id.W)


def test_random_pair_passes_the_controller_arguments():
    c = random_pair("bayes", lam=(0.7, 0.3), sig2=(1.0, 2.0))
    assert (c.strategy.name, c.lam.tolist(), c.sig2.tolist()) == ("bayes", [0.7, 0.3],
                                                                   [1.0, 2.0])


@pytest.mark.parametrize("kw,pattern", [
    ({"n": 0}, r"n must be an integer >= 1, got 0"),
    ({"fd_scale": -1.0}, r"fd_scale must be finite and >= 0, got -1\.0"),
    ({"id_scale": float("inf")}, r"id_scale must be finite and >= 0, got inf")])
def test_random_modules_reject_bad_arguments(kw, pattern):
    with pytest.raises(ValueError, match=pattern):
        random_modules(**kw)
