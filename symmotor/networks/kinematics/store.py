"""The store of trained kinematic nets: a checked pair of files per folder, loaded when the
parameters match, trained and saved otherwise, damaged files set aside."""
from __future__ import annotations

import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import NamedTuple

import numpy as np

from symmotor.model.params import ArmParams
from symmotor.networks.kinematics.errors import fk_errors, ik_errors, rms_mm
from symmotor.networks.kinematics.params import (KinematicParams, fk_grid, ik_grid, new_fk_net, new_ik_net,
                        quick_params, validation_mesh)
from symmotor.networks.kinematics.training import init_ik, train_fk, train_ik
from symmotor.networks.rbf import RBFNet
from symmotor.util.io import file_lock

__all__ = ["save_models", "load_models", "load_or_train", "KinematicModels"]


class KinematicModels(NamedTuple):
    """A trained pair: ``(fk, ik, info)``; ``info`` holds parameters and validation.

    Parameters
    ----------
    fk : RBFNet
        Forward kinematic net theta -> x.
    ik : RBFNet
        Inverse kinematic net x_d -> theta.
    info : dict
        Metadata stored with the nets (parameters, validation RMS, how obtained).
    """

    fk: RBFNet
    ik: RBFNet
    info: dict


def _meta_key(kp, arm_params):
    return {"kinematic_params": asdict(kp), "arm_params": asdict(arm_params or ArmParams())}


def _jsonable(d):
    import json
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist")
                                 else str(o)))


def _pair_id(fk, ik):
    """Hash of both nets' weights: stored in both files, so that a forward and an inverse
    net from different trainings are never loaded as one pair."""
    import hashlib
    h = hashlib.sha256()
    for net in (fk, ik):
        h.update(np.ascontiguousarray(net.W, dtype=float).tobytes())
    return h.hexdigest()[:16]


def save_models(out_dir, fk: RBFNet, ik: RBFNet, kp: KinematicParams | None = None,
                arm_params=None, **metadata):
    """Save both nets as ``out_dir/fk.npz`` and ``out_dir/ik.npz`` (:meth:`RBFNet.save`,
    each with a checksum and the id of the pair).

    Parameters
    ----------
    out_dir : str or Path
        Folder (created if needed), e.g. ``out/models``.
    fk, ik : RBFNet
        The nets.
    kp : KinematicParams, optional
        Parameters they were trained with (stored; :func:`load_or_train` compares them).
    arm_params : ArmParams, optional
        Arm they were trained on (stored likewise).
    **metadata
        JSON-serialisable extras (e.g. validation RMS).

    Returns
    -------
    tuple of Path
        The two files.
    """
    out_dir = Path(out_dir)
    key = _jsonable(_meta_key(kp or KinematicParams(), arm_params))
    extra = _jsonable(metadata)
    paths = out_dir / "fk.npz", out_dir / "ik.npz"
    pair = _pair_id(fk, ik)
    fk.save(paths[0], **key, **extra, pair=pair)
    ik.save(paths[1], **key, **extra, pair=pair)
    return paths


def _load_checked(out_dir, kp, arm_params):
    """``(models, damaged)``: the nets (None if missing, trained with other parameters
    or damaged) and ``[(path, reason)]`` of the files that are damaged."""
    out_dir = Path(out_dir)
    paths = out_dir / "fk.npz", out_dir / "ik.npz"
    if not all(p.exists() for p in paths):
        return None, []
    loaded, damaged = [], []
    for path, grid in zip(paths, (fk_grid(kp), ik_grid(kp))):
        try:
            net, meta = RBFNet.load(path)
        except ValueError as exc:
            damaged.append((path, str(exc)))
            continue
        loaded.append((path, grid, net, meta))
    key = _jsonable(_meta_key(kp, arm_params))
    if any(any(m.get(k) != v for k, v in key.items()) for *_, m in loaded):
        return None, damaged           # trained with other parameters: retrain
    for path, grid, net, meta in loaded:   # the right parameters but not the right net
        if net.grid != grid or net.n_out != 2:
            damaged.append((path, f"{path}: holds a net on {net.grid} with {net.n_out} "
                                  f"outputs, the parameters need {grid} with 2"))
    if damaged:
        return None, damaged
    (_, _, fk, mf), (_, _, ik, mi) = loaded
    pair = _pair_id(fk, ik)
    if not mf.get("pair") == mi.get("pair") == pair:
        why = (f"{paths[0]} and {paths[1]} are not one trained pair (pair ids "
               f"{mf.get('pair')}, {mi.get('pair')}; weights give {pair})")
        return None, [(p, why) for p in paths]
    return KinematicModels(fk, ik, {**mf, "loaded_from": str(out_dir)}), []


def load_models(out_dir, kp: KinematicParams | None = None, arm_params=None):
    """Load the nets saved by :func:`save_models` if they match ``kp`` and the arm.

    Parameters
    ----------
    out_dir : str or Path
        Folder holding ``fk.npz`` and ``ik.npz``.
    kp : KinematicParams, optional
        Expected training parameters.
    arm_params : ArmParams, optional
        Expected arm.

    Returns
    -------
    KinematicModels or None
        ``None`` if a file is missing or was trained with other parameters.

    Raises
    ------
    ValueError
        Naming the file if one is damaged, altered, holds non-finite weights or does not
        belong with the other (:func:`load_or_train` sets such files aside and retrains).
    """
    models, damaged = _load_checked(out_dir, kp or KinematicParams(), arm_params)
    if damaged:
        raise ValueError(damaged[0][1])
    return models


def load_or_train(out_dir, kp: KinematicParams | None = None, arm_params=None,
                  quick=False, progress=None):
    """The kinematic nets of section 7.3: loaded from ``out_dir`` or trained and saved.

    A damaged file (unreadable, altered, non-finite weights, not one of the pair) is
    reported on stderr by path in one line, set aside as ``fk.bad`` / ``ik.bad``, and
    both nets are retrained.

    Training: forward net from zero (:func:`train_fk`), then the inverse net by the
    distal teacher through it (:func:`init_ik`, :func:`train_ik`), all per ``kp``.

    Parameters
    ----------
    out_dir : str or Path
        Folder of ``fk.npz`` / ``ik.npz`` (e.g. ``out/models``).
    kp : KinematicParams, optional
        Parameters (thesis defaults; :func:`quick_params` of them if ``quick``).
    arm_params : ArmParams, optional
        Arm.
    quick : bool
        Use :func:`quick_params` (seconds instead of about a minute).
    progress : callable, optional
        ``progress(iterable, total=, label=)`` wrapper.

    Returns
    -------
    KinematicModels
        ``(fk, ik, info)``; index 1 is the inverse net.
    """
    kp = kp or KinematicParams()
    if quick:
        kp = quick_params(kp)
    # processes that need the nets at once train them once: the others wait, then load
    with file_lock(Path(out_dir) / ".kinematics.lock"):
        return _load_or_train(out_dir, kp, arm_params, progress)


def _load_or_train(out_dir, kp, arm_params, progress):
    found, damaged = _load_checked(out_dir, kp, arm_params)
    if found is not None:
        return found
    for path, reason in damaged:
        bad = path.with_suffix(".bad")
        try:
            path.replace(bad)
        except FileNotFoundError:  # another process set it aside
            pass
        print(f"symmotor: damaged model set aside as {bad} and retrained: {reason}",
              file=sys.stderr)
    t0 = time.time()
    fk = new_fk_net(kp)
    train_fk(fk, kp, arm_params, progress=progress)
    ik = init_ik(new_ik_net(kp), kp, arm_params)
    train_ik(ik, fk, kp, arm_params, progress=progress)
    V = validation_mesh(kp)
    info = {"fk_rms_mm": rms_mm(fk_errors(fk, V, arm_params)),
            "ik_rms_mm": rms_mm(ik_errors(ik, V, arm_params)),
            "train_wall_s": time.time() - t0}
    save_models(out_dir, fk, ik, kp, arm_params, **info)
    return KinematicModels(fk, ik, {**info, **_jsonable(_meta_key(kp, arm_params))})
