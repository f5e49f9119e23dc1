"""Sweeps: many solver runs over a grid, on an executor, cached on disk.

* :mod:`solver.sweeps.thresholds`: settlement-depth thresholds of comfort and safety per
  (speed, wavelength, seed) cell (bracketing + Brent on the solver), :class:`ThresholdTable`;
* :mod:`solver.sweeps.surfaces`: peak indices over speed x wavelength x depth
  (:class:`ResponseSurface`);
* :mod:`solver.sweeps.driver`: the generic cell driver (:func:`run_cells`: per-cell cache,
  pending cells on an executor, progress) and the grid checks the sweeps share;
* :mod:`solver.sweeps.parallel`: one :class:`concurrent.futures.Executor` interface
  (in-process, local process pool, Dask) and ``blas_threads``;
* :mod:`solver.sweeps.result_cache`: the content-hashed on-disk result cache.

The modules sit on top of the physics (:mod:`solver.simulate`, :mod:`solver.fast`), which
never imports them. This ``__init__`` imports nothing, so that ``solver.sweeps.parallel``
(used by :mod:`solver.full_evaluator` and the calibration) loads without the sweeps.
"""
