"""DAgger with the privileged expert: on-policy rollouts labelled by the expert, aggregated, trained on.

``actor`` (who drives each step), ``collect`` (the aggregate dataset and the rollouts), ``loop`` (the
iterations, resumable), ``report`` (the per-iteration table and plot). Entry point: ``mtlfd-dagger``.
"""
