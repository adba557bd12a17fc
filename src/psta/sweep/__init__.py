"""Monte Carlo sweeps and gain tuning on a Dask cluster (``psta sweep``, ``psta tune``).

Layer: after :mod:`psta.analysis` (it uses its metrics and table helpers),
before :mod:`psta.cli`.

``spec``
    the TOML formats of sweeps and tunings, validated with :mod:`psta.schema`;
``samples``
    distributions and the seeded draw (sample ``i`` is a function of
    ``(seed, i)`` only), chunking;
``worker``
    what a Dask worker runs: one chunk of samples as batched rollouts
    (:func:`psta.experiments.batches.fly_batch`), falling back to
    :func:`psta.experiments.assembly.fly` per sample where a batch cannot express
    the sample (sensor noise and other faults, non-jittable controllers,
    the MuJoCo plant); one tuning trial;
``engine``
    the Dask client (an embedded ``LocalCluster`` or ``--scheduler``), the
    sweep driver, per-chunk Parquet files and resume;
``summary``
    the summary figure and markdown table of a sweep;
``tune``
    the Optuna ask-and-tell driver and the exported best gains.
"""
