"""``symmotor sweep``: reproduce sections over seeds and a grid of ``--set`` options on
dask.distributed, into a labelled store, with a statistical report.

One job is one ``(seed, grid point)``: :func:`run_job` runs
:func:`symmotor.reproduce.report.run_sections` in the job's own folder
``DIR/jobs/<fingerprint>/`` (its ``results.json``, ``report.md``, ``figures/`` and
``log.txt``). The job's ``models/`` and ``checkpoints/`` are links into a folder shared by
the jobs of the same seed, ``DIR/shared/seed-<s>/`` (``seed-<s>-quick`` with ``--quick``):
kinematic nets and task checkpoints are checked against their settings when loaded and
written atomically (``shared=`` / ``--shared FOLDER`` puts the per-seed folders elsewhere,
so that several sweeps reuse one seed's trained models), so jobs of one seed reuse them and two jobs of a seed running at once
at worst both train the same (identical) models. Jobs are submitted grid point by grid
point, seed by seed, so with at least as many seeds as workers the jobs running together
have different seeds and a seed's later jobs find its models trained. Compiled kernels
are shared through ``$SYMMOTOR_CACHE``.

A job ends by writing ``job.json`` (its status, error and wall time); a job whose
``job.json`` says ``ok`` for the same fingerprint (sections, seed, options, quick flag,
package version) is skipped on a rerun, so an interrupted sweep resumes. A job that fails
is recorded with its error and the sweep goes on; a worker killed mid-job has the job run
again on another worker (the scheduler reschedules it; ``retries`` covers errors raised
outside the sections).

The client process alone writes ``DIR/sweep.zarr``, an xarray Dataset with dimensions
``seed`` and one per grid key: one variable per numeric or string leaf of the sections'
JSON, named by its path (``task1.rms_mm.total``; lists of up to :data:`MAX_LIST` entries
give ``path.0``, ``path.1``, ...; longer lists stay in the job's JSON only), and per job
``status`` (``ok``, ``failed``, ``pending``), ``wall_s``, ``error`` and ``fingerprint``.
The store is rewritten as jobs complete (a new copy swapped in, at most every few
seconds) and once at the end.

:func:`write_report` reads the store and writes ``DIR/sweep.md`` and ``DIR/figures/``:
per variable and grid point the mean, standard deviation and 95 % confidence interval over
seeds (t distribution), the fraction of seeds meeting criteria such as
``task1.rms_mm.total<=4`` or ``task3_stable.verdict==partitioned and stable``, strip and
box plots per grid point, and each metric against each grid key with its CI band.
"""
from symmotor.reproduce.sweep import job, plan, report, run, store
from symmotor.reproduce.sweep.job import *  # noqa: F401,F403
from symmotor.reproduce.sweep.plan import *  # noqa: F401,F403
from symmotor.reproduce.sweep.report import *  # noqa: F401,F403
from symmotor.reproduce.sweep.run import *  # noqa: F401,F403
from symmotor.reproduce.sweep.store import *  # noqa: F401,F403

__all__ = [*plan.__all__, *job.__all__, *store.__all__, *run.__all__, *report.__all__]
