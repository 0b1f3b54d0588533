"""Fault injection on the files a run keeps: a damaged checkpoint or model is reported by
path, set aside (``.bad``) and retrained to the same numbers; ``symmotor reproduce`` killed
(SIGKILL) at random events of a task and rerun ends with the results of an uninterrupted
run, the domain statistics included."""
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from symmotor.control.controller import Controller
from symmotor.control.protocol import Block
from symmotor.control.training import train
from symmotor.model.params import MoveParams
from symmotor.networks.kinematics import load_or_train, quick_params
from symmotor.util.io import write_checked_npz
from symmotor.recipes import empty_module
from tests.fault_points import events_of, start_paused, symmotor
from symmotor.reproduce.compare import numeric_leaves

SEED = int(os.environ.get("SYMMOTOR_FAULT_SEED", "20240612"))
MOVE = MoveParams(duration=0.2, sim_time=0.2)


# -- damage ------------------------------------------------------------------------------

def _contents(path):
    with np.load(path) as d:
        arrays = {k: d[k].copy() for k in d.files}
    return arrays, json.loads(str(arrays.pop("meta")))


def truncated(path):
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def random_bytes(path):
    path.write_bytes(random.Random(SEED).randbytes(path.stat().st_size))


def nan_weights(path):
    """NaN in the first weight matrix, the checksum recomputed (fingerprint and metadata
    intact): only the finiteness check can tell."""
    arrays, meta = _contents(path)
    meta.pop("sha256")
    key = "W" if "W" in arrays else "W0"
    arrays[key].flat[0] = np.nan
    write_checked_npz(path, arrays, meta)


def nan_weights_unsigned(path):
    arrays, meta = _contents(path)
    key = "W" if "W" in arrays else "W0"
    arrays[key].flat[0] = np.nan
    np.savez(path, meta=json.dumps(meta), **arrays)


def broken_metadata(path):
    arrays, _ = _contents(path)
    np.savez(path, meta='{"name": "ik", "n_out": 2, "grid": {', **arrays)


DAMAGE = [truncated, random_bytes, nan_weights, nan_weights_unsigned, broken_metadata]


def _damage_message(err, path):
    lines = [ln for ln in err.splitlines() if "damaged" in ln]
    assert len(lines) == 1, err
    assert str(path) in lines[0] and str(path.with_suffix(".bad")) in lines[0]
    assert "Traceback" not in err
    return lines[0]


# -- checkpoints -------------------------------------------------------------------------

def _controller():
    return Controller([empty_module(2, 2, "a"), empty_module(2, 2, "b")], move=MOVE,
                      lam=[0.9, 0.1], sig2=[0.3, 10.0])


def _domain(ctrl):
    return [getattr(m, k).stats.to_dict() for m in ctrl.modules for k in ("fd", "id")]


@pytest.fixture(scope="module")
def reference_training(tmp_path_factory):
    """One controller (its compiled move reused), its starting state, a block, the
    trained reference and the folder of its checkpoint."""
    block = Block("t", reaches=16, field={"b_c": 40.0}, seed=4, record_every=1)
    ctrl = _controller()
    start = ctrl.state
    folder = tmp_path_factory.mktemp("checkpoints")
    hist = train(ctrl, block, checkpoint=folder)
    return ctrl, start, block, (ctrl.state, hist, _domain(ctrl)), folder


@pytest.mark.parametrize("damage", DAMAGE, ids=lambda f: f.__name__)
def test_damaged_checkpoint_is_set_aside_and_retrained(tmp_path, capsys, damage,
                                                       reference_training):
    ctrl, start, block, (state, h_ref, domain), folder = reference_training
    (original,) = folder.glob("t-*.npz")
    path = tmp_path / original.name
    shutil.copy(original, path)
    damage(path)
    capsys.readouterr()
    ctrl.state = start
    hist = train(ctrl, block, checkpoint=tmp_path)
    _damage_message(capsys.readouterr().err, path)
    assert path.with_suffix(".bad").exists()
    assert ctrl.state == state and hist["recorded"] == h_ref["recorded"]
    assert hist["trials"] == h_ref["trials"] and _domain(ctrl) == domain
    ctrl.state = start                         # the retrained checkpoint loads cleanly
    train(ctrl, block, checkpoint=tmp_path)
    assert capsys.readouterr().err == "" and ctrl.state == state


# -- kinematic models --------------------------------------------------------------------

KP = replace(quick_params(), passes=1, ik_passes=1, mesh=0.04)


@pytest.fixture(scope="module")
def reference_models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("models")
    return load_or_train(folder, KP), folder


@pytest.mark.parametrize("name,damage", [("ik", truncated), ("ik", random_bytes),
                                         ("ik", nan_weights), ("ik", broken_metadata),
                                         ("fk", truncated)],
                         ids=lambda v: getattr(v, "__name__", v))
def test_damaged_model_is_set_aside_and_retrained(tmp_path, capsys, name, damage,
                                                  reference_models):
    reference, folder = reference_models
    for f in ("fk.npz", "ik.npz"):
        shutil.copy(folder / f, tmp_path / f)
    path = tmp_path / f"{name}.npz"
    damage(path)
    capsys.readouterr()
    models = load_or_train(tmp_path, KP)
    line = _damage_message(capsys.readouterr().err, path)
    assert "retrained" in line and path.with_suffix(".bad").exists()
    assert "loaded_from" not in models.info          # retrained, not loaded
    np.testing.assert_array_equal(models.ik.W, reference.ik.W)
    np.testing.assert_array_equal(models.fk.W, reference.fk.W)
    again = load_or_train(tmp_path, KP)              # the new files load cleanly
    assert capsys.readouterr().err == "" and again.info["loaded_from"] == str(tmp_path)


# -- SIGKILL and rerun -------------------------------------------------------------------

def reproduce_cmd(out):
    return symmotor("reproduce", "--quick", "--only", "task1", "--out", out)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The numeric results of an uninterrupted run, and its events (unique names only, so
    that a rerun that resumes pauses where it is meant to)."""
    out = tmp_path_factory.mktemp("reference")
    events = events_of(reproduce_cmd(out))
    leaves = numeric_leaves(json.loads((out / "results.json").read_text()))
    assert any(k.startswith("task1.outside_domain.") for k in leaves)
    return leaves, [e for e in events if events.count(e) == 1]


def _kill_at(out, point):
    """Start a run, SIGKILL it once it has paused at the event ``point``."""
    victim, _ = start_paused(reproduce_cmd(out), point)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(timeout=60) == -signal.SIGKILL
    victim.stderr.close()


def _finish_and_compare(out, expected):
    rerun = subprocess.run(reproduce_cmd(out), stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    err = rerun.stderr
    assert "damaged" not in err and "Traceback" not in err, err   # a kill damages nothing
    final = numeric_leaves(json.loads((out / "results.json").read_text()))
    assert final == expected


@pytest.mark.parametrize("slow", ["", "0.2"], ids=["full speed", "slowed down"])
def test_sigkill_during_training_then_rerun(tmp_path, uninterrupted, slow, monkeypatch):
    monkeypatch.setenv("SYMMOTOR_SLOW", slow)   # every event slowed down: the same verdict
    expected, events = uninterrupted
    sets = [e for e in events if " of task1 written" in e]   # a set checkpointed
    assert len(sets) >= 2
    point = random.Random(SEED).choice(sets[:-1])             # more sets to come
    _kill_at(tmp_path, point)
    done = sorted(tmp_path.glob("checkpoints/task1-*.npz"))
    assert done and not (tmp_path / "results.json").exists()
    _finish_and_compare(tmp_path, expected)


@pytest.mark.slow
def test_sigkill_at_random_points_then_rerun(tmp_path, uninterrupted):
    expected, events = uninterrupted
    # Kinematic nets, task training, validation, figures and results, in one folder; the
    # second run resumes from what the first left and is killed at a later event. A
    # resumed block counts its progress from the set it resumes at, so the progress steps
    # of the blocks ("task1 2/2") are left out (their "set K of task1 written" stay).
    blocks = {e.split(" of ")[1].removesuffix(" written") for e in events
              if re.fullmatch(r"task1: set \d+ of .+ written", e)}
    inside = [e for e in events if e != "task1: result written"
              and not any(re.fullmatch(rf"task1: {re.escape(b)} \d+/\d+", e) for b in blocks)]
    for i in sorted(random.Random(SEED + 1).sample(range(len(inside)), 2)):
        _kill_at(tmp_path, inside[i])
    _finish_and_compare(tmp_path, expected)
