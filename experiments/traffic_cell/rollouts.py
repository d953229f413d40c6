"""Which episodes of a DAgger aggregate are rollouts: the filter the traffic-cell scripts share.

``mtlfd-dagger`` writes each rollout with ``source: dagger``, its iteration and its beta in the
episode's attributes (:mod:`mtlfd.dagger.collect`); demonstrations have none of them. The studies
here read only the on-policy states of the later iterations, so they select by those attributes.
"""

from __future__ import annotations

from typing import Any

from mtlfd.data import store


def rollout_attrs(
    demos: store.DemoStore, from_iteration: int = 1, beta: float | None = None
) -> dict[int, dict[str, Any]]:
    """``{episode: attributes}`` of the DAgger rollouts of iterations >= ``from_iteration`` in
    ``demos`` (demonstrations left out), and with ``beta`` only those driven with that beta."""
    found = {episode: demos.attrs(episode) for episode in demos.episodes}
    return {
        episode: attrs
        for episode, attrs in found.items()
        if attrs.get("source") == "dagger"
        and int(attrs.get("iteration", 0)) >= from_iteration
        and (beta is None or float(attrs.get("beta", 1.0)) == beta)
    }
