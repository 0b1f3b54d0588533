"""Tests of the compiled kernels (:mod:`symmotor.kernel`): the cache (builds on another
filesystem's TMPDIR, damaged cached libraries, two processes building one library, keys
that follow the C helper files' bytes) and the fast kernel.

Every compile-and-load runs in a subprocess: a process that loads a damaged library dies of
a bus error, which must fail the test, not the test run.
"""
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from symmotor.kernel.build import FAST_FLAGS, REFERENCE_FLAGS, jit_available, kernel_flags
from symmotor.kernel.helpers import tuned_helpers
from symmotor.kernel.inplace import InplaceKernel, step_work
from symmotor.kernel.rewrite import batched_exp
from tests.reference_controllers import CONFIGS, assert_same_runs, make

pytestmark = pytest.mark.skipif(not jit_available(), reason="no C compiler")

SCRIPT = textwrap.dedent("""
    import sys
    import casadi as ca
    from symmotor.kernel.build import compiled
    scale, gate = float(sys.argv[1]), sys.argv[2] == "gate"
    if gate:  # say so, and wait for "go": concurrent processes call compiled() together
        print("ready", file=sys.stderr, flush=True)
        assert sys.stdin.readline() == "go\\n"
    x = ca.SX.sym("x", 3)
    f = ca.Function("cgtest", [x], [ca.sin(x) * scale])
    g = compiled(f, verbose=True)
    print(type(g).__name__, float(g([1.0, 2.0, 3.0])[0]))
""")


def _env(cache, **extra):
    env = {k: v for k, v in os.environ.items() if k != "SYMMOTOR_NO_JIT"}
    return {**env, "SYMMOTOR_CACHE": str(cache), **extra}


def compile_once(cache, scale, **env):
    """Compile and call ``sin(x) * scale`` in a fresh process; returns the process."""
    return subprocess.run([sys.executable, "-c", SCRIPT, repr(scale), ""],
                          env=_env(cache, **env), capture_output=True, text=True, timeout=120)


def check_ok(proc, scale):
    assert proc.returncode == 0, proc.stderr
    kind, value = proc.stdout.split()
    assert kind == "Function" and float(value) == pytest.approx(math.sin(1.0) * scale)


def libraries(cache):
    return sorted(Path(cache).glob("cgtest_*.so"))


@pytest.mark.slow
def test_tmpdir_on_another_filesystem(tmp_path):
    shm = Path("/dev/shm")
    if not shm.is_dir() or not os.access(shm, os.W_OK):
        pytest.skip("no writable /dev/shm")
    if shm.stat().st_dev == tmp_path.stat().st_dev:
        pytest.skip("/dev/shm is on the cache's filesystem")
    proc = compile_once(tmp_path / "cache", 2.0, TMPDIR=str(shm))
    check_ok(proc, 2.0)
    assert "compiled cgtest" in proc.stderr
    (so,) = libraries(tmp_path / "cache")
    assert sorted(p.name for p in so.parent.iterdir()) == [so.name, so.name + ".json",
                                                           so.name + ".lock"]


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["truncate", "overwrite"])
def test_damaged_library_is_detected_and_rebuilt(tmp_path, damage):
    cache = tmp_path / "cache"
    check_ok(compile_once(cache, 3.0), 3.0)
    (so,) = libraries(cache)
    size = so.stat().st_size
    if damage == "truncate":
        os.truncate(so, 1000)
    else:  # same size, bytes changed in the middle
        with open(so, "r+b") as fh:
            fh.seek(size // 2)
            fh.write(b"\xff" * 64)
    proc = compile_once(cache, 3.0)
    check_ok(proc, 3.0)
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("symmotor:")]
    assert len(lines) == 1 and str(so) in lines[0] and "rebuilding" in lines[0], proc.stderr
    assert "damaged" in lines[0]
    assert so.stat().st_size == size
    again = compile_once(cache, 3.0)  # verified now: no message, no build
    check_ok(again, 3.0)
    assert again.stderr == ""


@pytest.mark.slow
def test_library_without_checksum_is_rebuilt(tmp_path):
    cache = tmp_path / "cache"
    check_ok(compile_once(cache, 5.0), 5.0)
    (so,) = libraries(cache)
    (so.parent / (so.name + ".json")).unlink()
    proc = compile_once(cache, 5.0)
    check_ok(proc, 5.0)
    assert "unverified" in proc.stderr and str(so) in proc.stderr


@pytest.mark.slow
def test_two_processes_compile_the_same_function_at_once(tmp_path):
    cache = tmp_path / "cache"
    procs = [subprocess.Popen([sys.executable, "-c", SCRIPT, "4.0", "gate"],
                              env=_env(cache), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    for p in procs:   # both have started and wait at the gate
        assert p.stderr.readline() == "ready\n", p.stderr.read()
    for p in procs:   # open the gate of both before either runs on
        p.stdin.write("go\n")
        p.stdin.flush()
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, outs):
        check_ok(subprocess.CompletedProcess(p.args, p.returncode, out, err), 4.0)
    assert sum(err.count("compiled cgtest") for _, err in outs) == 1  # built once
    assert not any("rebuilding" in err for _, err in outs)
    assert len(libraries(cache)) == 1
    assert not [p for p in cache.iterdir() if p.name.startswith(".build-")]


def _helper_copies(tmp_path, file, old, new):
    """Two copies of the package's C helper folder: ``same`` unchanged, ``edited`` with
    ``old`` replaced by ``new`` (once) in helper ``file``."""
    import shutil
    from importlib import resources
    with resources.as_file(resources.files("symmotor.kernel") / "c") as folder:
        same = shutil.copytree(folder, tmp_path / "same")
        edited = shutil.copytree(folder, tmp_path / "edited")
    text = (edited / file).read_text()
    assert text.count(old) == 1
    (edited / file).write_text(text.replace(old, new))
    return same, edited


def test_cache_key_follows_the_bytes_of_the_c_helpers(tmp_path):
    """One changed byte in a comment of a helper gives a new library; an unchanged copy of
    the helper folder, elsewhere, reuses the package's."""
    from symmotor.kernel.helpers import HELPERS_ENV
    cache = tmp_path / "cache"
    same, edited = _helper_copies(tmp_path, "mtimes_dense.c", "in registers", "in Registers")
    first = compile_once(cache, 6.0)
    check_ok(first, 6.0)
    assert "compiled cgtest" in first.stderr and len(libraries(cache)) == 1
    again = compile_once(cache, 6.0, **{HELPERS_ENV: str(same)})
    check_ok(again, 6.0)
    assert again.stderr == "" and len(libraries(cache)) == 1  # the same key, no build
    other = compile_once(cache, 6.0, **{HELPERS_ENV: str(edited)})
    check_ok(other, 6.0)
    assert "compiled cgtest" in other.stderr and len(libraries(cache)) == 2
    assert compile_once(cache, 6.0, **{HELPERS_ENV: str(edited)}).stderr == ""


def test_kernel_cache_key_follows_the_bytes_of_the_c_helpers(tmp_path, monkeypatch):
    """The same for the fast kernel and a helper only its driver reads."""
    from symmotor.kernel.helpers import HELPERS_ENV, helpers
    same, edited = _helper_copies(tmp_path, "fast_passes.c", "four accumulators",
                                  "four Accumulators")
    monkeypatch.setenv("SYMMOTOR_CACHE", str(tmp_path / "cache"))
    step = _deferrable_step(4)
    keys, digests = {}, {}
    for label, folder in (("package", None), ("same", same), ("edited", edited)):
        if folder is None:
            monkeypatch.delenv(HELPERS_ENV, raising=False)
        else:
            monkeypatch.setenv(HELPERS_ENV, str(folder))
        keys[label] = InplaceKernel(step, 0.1, 3, mode="fast").cache_key
        digests[label] = helpers().digest
    assert keys["same"] == keys["package"] and digests["same"] == digests["package"]
    assert keys["edited"] != keys["package"] and digests["edited"] != digests["package"]
    assert len(list((tmp_path / "cache").glob("defer_kernel_fast_*.so"))) == 2
    monkeypatch.setenv(HELPERS_ENV, str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="missing"):
        helpers()


# -- the fast kernel: the interpreted path within FAST_HAND_TOL / FAST_WEIGHT_RTOL ---------
def _assert_fast_agrees(a, b, **kw):
    """``b`` through the fast kernel against ``a`` interpreted: every record, lambda,
    sigma^2 and z within FAST_HAND_TOL, weights within FAST_WEIGHT_RTOL of the largest."""
    from symmotor.reproduce.bench import FAST_HAND_TOL, FAST_WEIGHT_RTOL
    assert_same_runs(a, b, "fast", atol=FAST_HAND_TOL, weight_rtol=FAST_WEIGHT_RTOL, **kw)


def test_fast_kernel_agrees_with_the_interpreted_path():
    a, b = make(), make()
    _assert_fast_agrees(a, b)
    kernel = b.move_function(jit="fast")
    assert isinstance(kernel, InplaceKernel) and kernel.mode == "fast"
    assert len(kernel.weights) == 4 and kernel.cut.g_alias  # in place; one shared g copy
    assert "-ffp-contract=fast" in kernel.flags
    ref = b.move_function(jit="kernel")
    assert ref.mode == "reference" and ref.cache_key != kernel.cache_key


@pytest.mark.slow
@pytest.mark.parametrize("config", range(len(CONFIGS)))
def test_fast_kernel_agrees_in_the_reference_kernels_configurations(config):
    strategy, params = CONFIGS[config]
    a, b = make(strategy, params), make(strategy, params)
    _assert_fast_agrees(a, b)
    assert len(b.move_function(jit="fast").weights) == 4


@pytest.mark.slow
def test_fast_kernel_agrees_in_a_channel_field():
    from symmotor.model.fields import channel_field, curl_field
    from symmotor.model.plant import Plant
    plant = Plant(field=curl_field() + channel_field())
    a, b = make(plant=plant), make(plant=plant)
    _assert_fast_agrees(a, b, field={"b_c": 40.0, "k_channel": 6000.0, "b_channel": 150.0})


@pytest.mark.slow
def test_fast_kernel_with_learned_ik_net_frozen_and_zero_responsibility():
    import numpy as np
    from symmotor.reproduce import bench
    ik = bench.ik_net()
    a, b = make("fixed", lam=(1.0, 0.0), ik=ik), make("fixed", lam=(1.0, 0.0), ik=ik)
    W1, V1 = b.modules[1].id.W.copy(), b.modules[1].fd.W.copy()
    _assert_fast_agrees(a, b)
    np.testing.assert_array_equal(b.modules[1].id.W, W1)  # lambda = 0: never applied
    np.testing.assert_array_equal(b.modules[1].fd.W, V1)
    kernel = b.move_function(jit="fast")
    assert kernel.applied[1] == 0 and kernel.applied[3] == 0
    _assert_fast_agrees(a, b, learn=False)
    assert not np.any(kernel.applied)


def _rank_one_step(n, reads_old=False):
    """The smallest step with a weight updated in place: ``W' = W + 0.5 c g^T``,
    ``s' = s + W' g`` (``reads_old``: plus ``W g``, the old weights read after the
    update)."""
    import casadi as ca
    W, g, c = ca.MX.sym("W", 2, n), ca.MX.sym("g", n), ca.MX.sym("c", 2)
    s, t = ca.MX.sym("s", 2), ca.MX.sym("t")
    W2 = W + 0.5 * ca.mtimes(c, g.T)
    s2 = s + ca.mtimes(W, g) + ca.mtimes(W2, g) if reads_old else s + ca.mtimes(W2, g)
    return ca.Function("reads_old" if reads_old else "rank_one", [s, W, t, g, c], [s2, W2],
                       ["s", "W", "t", "g", "c"], ["s_next", "W_next"])


def _rank_one_reference(s, W, g, c, steps):
    """:func:`_rank_one_step` over ``steps`` steps in numpy: ``(s, W)``."""
    import numpy as np
    s, W = s.copy(), W.copy()
    for _ in range(steps):
        W = W + 0.5 * np.outer(c, g)
        s = s + W @ g
    return s, W


def test_kernel_refuses_a_step_that_reads_old_weights_after_the_update():
    import numpy as np
    k = InplaceKernel(_rank_one_step(3), 0.1, 3)
    assert k.weights == [(1, 1)] and k.cut.post_out == [0]
    sv, Wv, gv, cv = np.array([1.0, 2.0]), np.arange(6.0).reshape(2, 3), np.ones(3), \
        np.array([0.1, -0.2])
    out = k(sv, Wv, gv, cv)
    ref_s, ref_W = _rank_one_reference(sv, Wv, gv, cv, 3)
    np.testing.assert_allclose(out[0].ravel(), ref_s, rtol=0, atol=1e-14)
    np.testing.assert_allclose(out[1], ref_W, rtol=0, atol=1e-14)
    with pytest.raises(ValueError, match="old value"):
        InplaceKernel(_rank_one_step(3, reads_old=True), 0.1, 3)


def test_fast_kernel_of_a_small_step_matches_numpy():
    import numpy as np
    step = _rank_one_step(37)
    k = InplaceKernel(step, 0.1, 4, mode="fast")
    rng = np.random.default_rng(1)
    sv, Wv, gv, cv = rng.standard_normal(2), rng.standard_normal((2, 37)), \
        rng.standard_normal(37), np.array([0.1, -0.2])
    out = k(sv, Wv, gv, cv)
    ref_s, ref_W = _rank_one_reference(sv, Wv, gv, cv, 4)
    np.testing.assert_allclose(out[0].ravel(), ref_s, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(out[1], ref_W, rtol=1e-14, atol=1e-14)
    assert k.applied[0] == 4
    k(sv, Wv, gv, np.zeros(2))  # c = 0: skipped
    assert k.applied[0] == 0
    with pytest.raises(ValueError, match="kernel mode"):
        InplaceKernel(step, 0.1, 4, mode="quick")


def test_fast_helpers_differ_from_the_reference_ones_only_in_the_product():
    src = ("void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x) {\n}\n"
           "void casadi_clear(casadi_real* x, casadi_int n) {\n}\n")
    ref, fast = tuned_helpers(src), tuned_helpers(src, fast=True)
    assert "__builtin_shuffle" in fast and "__builtin_shuffle" not in ref
    assert ref.count("memset") == fast.count("memset") > 0  # the same clear
    assert kernel_flags("reference") == REFERENCE_FLAGS
    fast_flags = kernel_flags("fast")
    assert fast_flags[:len(FAST_FLAGS)] == FAST_FLAGS
    assert "-ffinite-math-only" not in fast_flags and "-ffast-math" not in fast_flags


def test_batched_exp_evaluates_each_activation_in_one_exp():
    """The fast kernel's rewrite: the Gaussians of the factors of one Kronecker product
    in one vector exp, the same values; a product whose factor reads another product's
    activation is rewritten after it (from the rewritten graph), and exps that are not
    factors of a Kronecker product are left alone."""
    import casadi as ca
    import numpy as np
    u = ca.MX.sym("u", 3)

    def gauss(x, n):
        return ca.exp(-(x - ca.DM(np.linspace(0, 1, n))) ** 2)
    g1 = ca.kron(ca.kron(gauss(u[0], 3), gauss(u[1], 4)), gauss(u[2], 2))
    W = ca.DM(np.random.default_rng(0).standard_normal((2, 24)))
    y = ca.mtimes(W, g1)  # a second activation of the first one's output
    g2 = ca.kron(gauss(y[0], 3), gauss(y[1], 3))
    f = ca.Function("acts", [u], [g1, g2, ca.exp(u)])
    fb = batched_exp(f)

    def exps(fn):
        return sorted(fn.instruction_MX(q).numel() for q in range(fn.n_instructions())
                      if fn.instruction_id(q) == ca.OP_EXP)
    assert exps(f) == [2, 3, 3, 3, 3, 4]
    assert exps(fb) == [3, 6, 9]  # u's own exp; one per activation
    for x in ([0.1, 0.5, 0.9], [-2.0, 3.0, 0.0]):
        for a, b in zip(f(x), fb(x)):
            np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-15, atol=0)


def test_kernel_buffers_are_aligned_copies():
    """A call's inputs lie on 64-byte boundaries (the fast helpers' vector loads never
    straddle two cache lines), the kernel never writes the caller's arrays, and the
    outputs hold none of the call's buffers."""
    import numpy as np
    step = _deferrable_step(4)
    k = InplaceKernel(step, 0.1, 3, mode="fast")
    s0, W0 = np.array([0.2, 0.7]), np.random.default_rng(2).standard_normal((2, 20))
    args = (s0, W0, np.array([0.3, -0.2]))
    bufs, x, p, rec, _ = k._prepare(args, 3)
    assert all(a % 64 == 0 for a in x + p + [rec[1]] if a is not None)
    for o in k._outputs(bufs, rec):
        assert o.flags.c_contiguous
        assert not any(np.shares_memory(o, b) for b in [*bufs.values(), rec[0]])
    W_before = W0.copy()
    k(*args)
    np.testing.assert_array_equal(W0, W_before)


def _deferrable_step(nb):
    """A 2-row weight W with activation kron(a, b) of the state (a of 5 rows, b of
    ``nb``): the product W g feeds the state, the update W + rate c g^T is not read after
    it (the fast kernel defers it)."""
    import casadi as ca
    import numpy as np
    s, W, t = ca.MX.sym("s", 2), ca.MX.sym("W", 2, 5 * nb), ca.MX.sym("t")
    x = ca.MX.sym("x", 2)
    a = ca.exp(-(s[0] - ca.DM(np.linspace(0, 1, 5))) ** 2)
    b = ca.exp(-(s[1] - ca.DM(np.linspace(0, 1.2, nb))) ** 2)
    g = ca.kron(a, b) if nb > 1 else ca.exp(-(s[0] + s[1] - ca.DM(np.linspace(0, 2, 5))) ** 2)
    y = ca.mtimes(W, g)
    c = ca.if_else(ca.norm_2(x - y) > 0.05, x - y, 0)  # a boundary layer: c = 0 inside it
    W2 = W + 0.3 * ca.mtimes(c, g.T)
    s2 = s + 0.05 * ca.vertcat(ca.sin(t) + y[0], y[1] - s[1])
    return ca.Function("defer", [s, W, t, x], [s2, W2, y], ["s", "W", "t", "x"],
                       ["s_next", "W_next", "y"])


@pytest.mark.parametrize("n_steps, nb", [(1, 4), (2, 4), (37, 4), (37, 3), (37, 5),
                                         (37, 8), (37, 1)])  # nb = 1: not a kron
def test_fast_kernel_defers_updates_into_the_next_product(n_steps, nb):
    import numpy as np
    step = _deferrable_step(nb)
    fast = InplaceKernel(step, 0.1, n_steps, mode="fast")
    ref = InplaceKernel(step, 0.1, n_steps, mode="reference")
    assert list(fast.deferred) == [1] and not ref.deferred
    # a Kronecker activation is passed as its factors, another one whole
    assert [e.numel() for e in fast.cut.act_parts[0]] == ([5, nb] if nb > 1 else [5])
    rng = np.random.default_rng(4)
    s0, W0 = rng.uniform(0, 1, 2), rng.standard_normal((2, 5 * nb))
    for W, x in ((np.zeros((2, 5 * nb)), np.zeros(2)), (W0, np.array([1e3, 1e3])),
                 (W0, np.array([0.3, -0.2]))):  # c = 0 throughout, never 0, either
        a, b = ref(s0, W, x), fast(s0, W, x)
        np.testing.assert_array_equal(fast.applied, ref.applied)
        for u, v in zip(a, b):
            np.testing.assert_allclose(v, u, rtol=1e-12, atol=1e-12)
    assert fast.applied[0] > 0
    wf, wr = step_work(fast, fast.applied), step_work(ref, ref.applied)
    assert wf["madds"] == wr["madds"]  # the same arithmetic, counted where it runs
    frac = fast.applied[0] / n_steps  # W read once, by the product; the update writes it
    assert wf["bytes"] == pytest.approx(wr["bytes"] - 8 * 2 * 5 * nb * frac)
    interp = [s0, W0]  # the step called n_steps times (CasADi's own evaluation)
    for k in range(n_steps):
        o = step(interp[0], interp[1], 0.1 * k, x)
        interp = [np.asarray(o[0]).ravel(), np.asarray(o[1])]
    np.testing.assert_allclose(b[1], interp[1], rtol=1e-12, atol=1e-9)


def test_identical_modules_stay_identical_in_the_fast_kernel():
    """The driver's loops are one function per kind, so two equal modules see the same
    arithmetic (with reassociation allowed, two inlined copies could round differently)."""
    import numpy as np
    from tests.reference_controllers import START, make
    from symmotor.model.trajectory import targets
    ctrl = make(lam=(0.5, 0.5))
    for m in ctrl.modules[1:]:
        m.fd.W, m.id.W = ctrl.modules[0].fd.W.copy(), ctrl.modules[0].id.W.copy()
    for g in targets()[:3]:
        ctrl.run_move(START, g, field={"b_c": 40.0}, jit="fast")
    a, b = ctrl.modules
    np.testing.assert_array_equal(a.fd.W, b.fd.W)
    np.testing.assert_array_equal(a.id.W, b.id.W)
    assert ctrl.lam[0] == ctrl.lam[1] and ctrl.sig2[0] == ctrl.sig2[1]
    assert ctrl.move_function(jit="fast").deferred  # the deferred path was exercised


@pytest.mark.parametrize("jit", ["kernel", "fast"])
def test_run_moves_equals_one_run_move_per_state(jit):
    import numpy as np
    from tests.reference_controllers import START, make
    from symmotor.model.trajectory import targets
    ctrl = make()
    init, goals = ctrl.state, targets()[:3]
    fields = [{"b_c": v} for v in (0.0, 20.0, 40.0)]
    states, runs = ctrl.run_moves([init] * 3, [START] * 3, goals, fields, jit=jit)
    for st, run, g, fld in zip(states, runs, goals, fields):
        ctrl.state = init
        r = ctrl.run_move(START, g, field=fld, jit=jit)
        for key in r:
            np.testing.assert_array_equal(run[key], r[key])
        for u, v in zip(st.W + st.V, ctrl.state.W + ctrl.state.V):
            np.testing.assert_array_equal(u, v)
        np.testing.assert_array_equal(st.lam, ctrl.lam)
    ctrl.state = init
    with pytest.raises(ValueError, match="one length"):
        ctrl.run_moves([init] * 2, [START] * 3, goals)
