"""Closed-loop evaluation and the ablation report (docs/benchmark.md).

* :mod:`~mtlfd.eval.evaluate` — :func:`~mtlfd.eval.evaluate.evaluate`, what ``mtlfd-evaluate`` and the
  DAgger loop run: a suite driven with the policy's training camera, results written;
* :mod:`~mtlfd.eval.policy` — ``Policy.from_checkpoint`` (a trained network), ``Policy.from_export``
  (an ``mtlfd-export`` artifact, through the runtime :mod:`mtlfd.deploy` registers) and ``ExpertPolicy``;
* :mod:`~mtlfd.eval.suites` — the ``SUITES`` registry: CoRL2017 tasks x NoCrash traffic x towns;
* :mod:`~mtlfd.eval.runner` — drives a suite in parallel processes, deterministically;
* :mod:`~mtlfd.eval.metrics` — per-episode scores, mean and 95% CI over seeds;
* :mod:`~mtlfd.eval.simlink` — the runner's one link to the simulator;
* :mod:`~mtlfd.eval.intervention` — ground-truth, shuffled or zeroed labels on the control path;
* :mod:`~mtlfd.eval.report` — a training multirun folder -> the paper's Figure 3 + a table.
"""
