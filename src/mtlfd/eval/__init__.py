"""Closed-loop evaluation, the ablation report and interpretability views (docs/benchmark.md).

* :mod:`~mtlfd.eval.policy` — ``Policy.from_checkpoint`` (a trained network), ``Policy.from_export``
  (an ``mtlfd-export`` artifact, :mod:`mtlfd.deploy`) and ``ExpertPolicy``;
* :mod:`~mtlfd.eval.suites` — the ``SUITES`` registry: CoRL2017 tasks x NoCrash traffic x towns;
* :mod:`~mtlfd.eval.runner` — drives a suite in parallel processes, deterministically;
* :mod:`~mtlfd.eval.metrics` — per-episode scores, mean and 95% CI over seeds;
* :mod:`~mtlfd.eval.simlink` — the runner's one link to the simulator;
* :mod:`~mtlfd.eval.report` — a training multirun folder -> the paper's Figure 3 + a table;
* :mod:`~mtlfd.eval.visualize` — overlay frames and clips (see also ``mtlfd.training.callbacks``).
"""
