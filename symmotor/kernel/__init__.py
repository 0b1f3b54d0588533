"""Compiled kernels: C generated from CasADi Functions, built once per machine and cached.

One job per module:

- :mod:`symmotor.kernel.build`: compiling and caching (flags, processor probes, kernel
  modes, checksums, locks): :func:`~symmotor.kernel.build.compiled`,
  :func:`~symmotor.kernel.build.compiled_c`.
- :mod:`symmotor.kernel.helpers`: the C helper files of ``symmotor/kernel/c`` and their
  patching into CasADi's generated C; their bytes are part of every cache key.
- :mod:`symmotor.kernel.rewrite`: rewrites of a step's expression graph (rank-one updates,
  the cut into ``pre`` and ``post``, Kronecker factors, batched ``exp``).
- :mod:`symmotor.kernel.driver`: the C driver of the in-place kernel (the loop over
  steps around a step's cut).
- :mod:`symmotor.kernel.inplace`: :class:`~symmotor.kernel.inplace.InplaceKernel`, many
  steps in one C loop with the weights updated in place, and its work count
  (:func:`~symmotor.kernel.inplace.step_work`).
- :mod:`symmotor.kernel.fold`: :class:`~symmotor.kernel.fold.FoldKernel`, a step folded
  over the samples of an online pass.

Reference mode is bit-identical to CasADi's interpreted (and generated) code; fast mode
may reorder sums (see :mod:`symmotor.kernel.inplace`).
"""
