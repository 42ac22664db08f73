"""
The benchmark runner's parts, which the command-line tools (``benchmarks.compare``, ``report``, ``variants``,
``tune``, ``publish``, ``summary``, ``aggregate``) and the probes (:mod:`benchmarks.probes`) are built from.

Layers, each importing only those above it (and the library, :mod:`sb3_intsac`, and the libraries it uses):

* :mod:`~benchmarks.runner.algos`: the vocabulary: algorithm names and their grammar, presets, a run's
  specification (:class:`~benchmarks.runner.algos.Run`) and the env settings of a run;
  :mod:`~benchmarks.runner.results`: the result files' format and the one atomic writer;
  :mod:`~benchmarks.runner.lifetime`: worker processes that end with their parent;
* :mod:`~benchmarks.runner.checkpoint`: a run's checkpoints (save, find the latest, claim a run);
  :mod:`~benchmarks.runner.statistics`: the numbers of the tables; :mod:`~benchmarks.runner.tables`: result files
  read, grouped and labelled;
* :mod:`~benchmarks.runner.zoo`: the glue to the launcher's RL Zoo experiment manager and its callbacks;
* :mod:`~benchmarks.runner.spec`: a run's identity (what a finished result or a checkpoint must match);
* :mod:`~benchmarks.runner.train`: one run, trained or evaluated; :mod:`~benchmarks.runner.bookkeeping`: which runs
  of a folder are left, writing a finished one; :mod:`~benchmarks.runner.trained`: a finished run's final policy;
* :mod:`~benchmarks.runner.execute`: where runs execute (local processes or Ray).
"""
