"""Experiments: a scenario turned into the engine's inputs, one constructor per object.

Above :mod:`psta.sim` (the engine, which flies a plant, a controller and a
:class:`~psta.sim.runner.Flight` and never reads a scenario) and below
:mod:`psta.analysis` and the command line.  Every command, the sweeps, the
tuner and the benchmarks build their runs here:

* :mod:`~psta.experiments.plants` -- :func:`~psta.experiments.plants.make_plant`,
  the plant a scenario names (rigid body or MuJoCo manipulator, its
  disturbance, its ``[faults]``) and its initial state;
* :mod:`~psta.experiments.assembly` -- the controller context, the controller
  from the scenario's gains and overrides, the flight spec, and
  :func:`~psta.experiments.assembly.build_run` (all of them at once);
  :func:`~psta.experiments.assembly.fly` runs one;
* :mod:`~psta.experiments.batches` -- the batch inputs of a scenario
  (seeded disturbances) and its batched rollouts;
* :mod:`~psta.experiments.runs` -- several controllers flown on one scenario;
* :mod:`~psta.experiments.speed` -- the speed benchmark (``psta bench speed``).
"""
