"""Intervention test of the paper's "guided" claim: feed the control path other auxiliary values.

MT-LfD's controls are computed from the observation *and* the predicted affordances, presence and
primitives (the auxiliary-task attention). If the network is really guided by them, replacing them
must matter: with the ground truth the controls should get better, with shuffled or zeroed values
worse. :func:`aux_override` builds the replacement for one batch, which goes to
``MTLfDNet.forward(..., aux_override=...)``; the network's own auxiliary outputs are unchanged, only
what feeds the control head is. Modes (:data:`INTERVENTIONS`):

* ``none``: the network's own predictions (the default path);
* ``gt``: the labels (:func:`~mtlfd.training.teacher_forcing.ground_truth_override`): affordances
  normalised by ``names.affordance_scales()`` (0 where absent), presence =
  ``affordance_mask``, primitives = the 0/1 labels;
* ``shuffle``: the labels of *another* window of the batch (a random derangement of the rows), so the
  values keep their distribution but lose their link to the image;
* ``zero``: all zeros (nothing present, no primitive).

:func:`intervention_control_mse` reports the validation control MSE under each mode;
:func:`run_interventions` does it for the jobs of a training (multi)run folder, on each job's own
validation split and best checkpoint, and writes ``<job>/interventions.json``, which ``mtlfd-report``
turns into a paired table (mode − none per seed)::

    python -m mtlfd.eval.intervention outputs/train/multiruns/<time>   # every job under it

Closed loop, :class:`InterventionPolicy` does the same while the network drives
(``mtlfd-evaluate checkpoint=... intervention=gt|shuffle|zero``). Each step the labels come from the
privileged world, the way the generator labels a frame: the affordances and presence of
:func:`mtlfd.sim.affordances.affordances`, and the primitives of the dataset's annotator over the last
frames, with the clean action of an expert that watches (it does not drive). The annotator's centred
window is cut at the current frame, since the future is not known yet. ``shuffle`` feeds the labels
of a random earlier frame, at least :data:`SHUFFLE_LAG_S` back, from the frames this policy has seen
(over all its episodes); before there is one it feeds the current labels.
"""

from __future__ import annotations

import argparse
import json
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mtlfd.training.teacher_forcing import ground_truth_override

INTERVENTIONS: tuple[str, ...] = ("none", "gt", "shuffle", "zero")
#: ``shuffle`` closed loop draws labels at least this many seconds older than the current frame.
SHUFFLE_LAG_S = 3.0
#: Label rows kept for ``shuffle`` closed loop (the oldest are dropped).
SHUFFLE_POOL = 5000
#: Written into each job folder by :func:`run_interventions`; read by ``mtlfd.eval.report``.
INTERVENTIONS_FILE = "interventions.json"


def check_intervention(mode: str) -> None:
    """Raises ValueError (one sentence) for a mode not in :data:`INTERVENTIONS`."""
    if mode not in INTERVENTIONS:
        raise ValueError(f"intervention={mode!r} is not one of {', '.join(INTERVENTIONS)}")


def derangement(n: int, generator: torch.Generator) -> torch.Tensor:
    """A random permutation of ``range(n)`` with no fixed point (identity for n < 2)."""
    # Sattolo's algorithm: a uniformly random cyclic permutation, hence without fixed points
    perm = list(range(n))
    for i in range(n - 1, 0, -1):
        j = int(torch.randint(0, i, (1,), generator=generator))
        perm[i], perm[j] = perm[j], perm[i]
    return torch.tensor(perm)


def aux_override(
    batch: Mapping[str, torch.Tensor], mode: str, generator: torch.Generator | None = None
) -> dict[str, torch.Tensor] | None:
    """The ``aux_override`` of one batch for ``mode`` (``None`` for ``none``).

    Args:
        batch: a training batch (raw ``affordances``, ``affordance_mask``, ``primitives``).
        mode: one of :data:`INTERVENTIONS`.
        generator: the random source of ``shuffle`` (seeded by the caller for repeatable numbers).
    """
    check_intervention(mode)
    if mode == "none":
        return None
    truth = ground_truth_override(batch)
    if mode == "zero":
        return {k: torch.zeros_like(v) for k, v in truth.items()}
    if mode == "shuffle":
        order = derangement(truth["affordances"].shape[0], generator or torch.Generator().manual_seed(0))
        return {k: v[order.to(v.device)] for k, v in truth.items()}
    return truth


class InterventionPolicy:
    """A checkpoint :class:`~mtlfd.eval.policy.Policy` whose control path is fed labels from the world.

    It has the policy's calls (``check_env``, ``reset(env)``, ``act(obs)``, ``last_output``), so the
    runner drives it like any other; see the module docstring for where each label comes from.

    Args:
        policy: the checkpoint policy.
        mode: ``gt``, ``shuffle`` or ``zero`` (``none`` is the plain policy).
        seed: seeds the ``shuffle`` draws.
    """

    def __init__(self, policy: Any, mode: str, seed: int = 0) -> None:
        check_intervention(mode)
        if mode == "none":
            raise ValueError("intervention=none is the plain policy; wrap only gt, shuffle or zero")
        from mtlfd.data.annotators import PrimitiveAnnotator
        from mtlfd.eval.policy import ExpertPolicy

        self.policy, self.mode = policy, mode
        self.name = f"{policy.name} [intervention={mode}]"
        self.annotator = PrimitiveAnnotator()
        self.expert = ExpertPolicy()
        self.rng = np.random.default_rng(seed)
        self.pool: list[dict[str, np.ndarray]] = []
        self._recent: deque[dict[str, Any]] = deque(maxlen=64)
        self._env: Any = None

    @property
    def last_output(self) -> dict[str, Any] | None:
        """The network's outputs of the last step (the overlay draws them)."""
        return self.policy.last_output

    def check_env(self, env: Any) -> None:
        """The wrapped policy's camera check."""
        self.policy.check_env(env)

    def reset(self, env: Any = None) -> None:
        """Starts an episode: the policy's history and the watching expert are reset on ``env``."""
        self.policy.reset(env)
        self.expert.reset(env)
        self._env = env.unwrapped
        self._recent.clear()

    def labels(self, obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        """The current frame's (1, ·) ``affordances``, ``affordance_mask``, ``primitives`` from the world."""
        from mtlfd.sim.affordances import affordances

        world = self._env.world
        values, mask = affordances(world)
        self._recent.append(
            {
                "controls": self.expert.act(obs),
                "speed": float(np.asarray(obs["speed"]).reshape(-1)[0]),
                "command": int(np.asarray(obs["command"]).reshape(-1)[0]),
                "in_junction": bool(world.in_junction),
                "manoeuvre": int(getattr(self.expert._expert, "manoeuvre", 0)),
                "affordances": values,
            }
        )
        arrays = {key: np.stack([np.asarray(r[key]) for r in self._recent]) for key in self._recent[0]}
        primitives = self.annotator(arrays, float(self._env.cfg.record_hz))[-1]
        return {"affordances": values[None], "affordance_mask": mask[None], "primitives": primitives[None]}

    def _shuffled(self, truth: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Another frame's labels: a random pool row at least :data:`SHUFFLE_LAG_S` older (or ``truth``)."""
        lag = max(1, round(SHUFFLE_LAG_S * float(self._env.cfg.record_hz)))
        eligible = len(self.pool) - lag
        drawn = self.pool[int(self.rng.integers(eligible))] if eligible > 0 else truth
        self.pool.append(truth)
        del self.pool[:-SHUFFLE_POOL]
        return drawn

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The network's controls with the mode's labels feeding its control path."""
        truth = self.labels(obs)
        fed = self._shuffled(truth) if self.mode == "shuffle" else truth
        batch = {key: torch.as_tensor(value) for key, value in fed.items()}
        override = aux_override(batch, "zero" if self.mode == "zero" else "gt")
        return self.policy.act(obs, aux_override=override)


@torch.no_grad()
def intervention_control_mse(
    net: torch.nn.Module,
    batches: Iterable[Mapping[str, torch.Tensor]],
    modes: Sequence[str] = INTERVENTIONS,
    seed: int = 0,
) -> dict[str, float]:
    """Validation control MSE (mean over samples and the 3 controls) under each intervention.

    Args:
        net: an ``MTLfDNet`` (put in eval mode here).
        batches: batches as the model sees them (after the datamodule's ``on_after_batch_transfer``).
        modes: which interventions to run; each sees the same batches.
        seed: seeds the ``shuffle`` derangements.

    Returns:
        mode -> control MSE.
    """
    for mode in modes:
        check_intervention(mode)
    net.eval()
    generator = torch.Generator().manual_seed(seed)
    total = dict.fromkeys(modes, 0.0)
    count = 0
    for batch in batches:
        for mode in modes:
            out = net(
                batch["frames"],
                batch["speed"],
                batch["command"],
                aux_override=aux_override(batch, mode, generator),
            )
            total[mode] += float(((out["controls"].float() - batch["controls"]) ** 2).sum())
        count += batch["controls"].numel()
    if count == 0:
        raise ValueError("no validation batches to run the interventions on")
    return {mode: value / count for mode, value in total.items()}


def run_interventions(
    root: str | Path, modes: Sequence[str] = INTERVENTIONS, max_batches: int | None = None, seed: int = 0
) -> dict[str, dict[str, float]]:
    """Runs :func:`intervention_control_mse` for every job under ``root`` (a run or multirun folder).

    Each job is read back as it trained: its ``.hydra/config.yaml`` gives the dataset and split
    (``data``; relative paths such as the default ``./data/...`` are read from the current folder, so
    run it from where training was launched), its ``checkpoints/best.ckpt`` (else ``last.ckpt``) the
    weights. The result is written to ``<job>/interventions.json``.

    Args:
        root: a training run folder or a multirun folder holding job folders.
        modes: the interventions to run.
        max_batches: validate on at most this many batches per job (None: the whole split).
        seed: seeds the shuffles.

    Returns:
        job folder -> mode -> control MSE.

    Raises:
        ValueError: an unknown mode, or no job folder with a checkpoint under ``root``.
    """
    from omegaconf import OmegaConf

    from mtlfd.data.datamodule import DemoDataModule
    from mtlfd.training.module import MTLfDModule
    from mtlfd.training.train import load_components

    for mode in modes:
        check_intervention(mode)
    load_components()
    jobs = sorted(p.parent for p in Path(root).rglob(".hydra") if (p.parent / "checkpoints").is_dir())
    jobs = [j for j in jobs if any((j / "checkpoints" / n).is_file() for n in ("best.ckpt", "last.ckpt"))]
    if not jobs:
        raise ValueError(f"no training job with checkpoints/best.ckpt or last.ckpt under {root}")
    results = {}
    for job in jobs:
        config = OmegaConf.load(job / ".hydra" / "config.yaml")
        data: dict[str, Any] = OmegaConf.to_container(config.data, resolve=True)  # type: ignore[assignment]
        data.update(augment=None, num_workers=0)
        dm = DemoDataModule.from_cfg(data)
        dm.setup("validate")
        best = job / "checkpoints" / "best.ckpt"
        module = MTLfDModule.load_from_checkpoint(
            best if best.is_file() else job / "checkpoints" / "last.ckpt", map_location="cpu"
        )

        def batches(dm: DemoDataModule = dm) -> Iterable[Mapping[str, torch.Tensor]]:
            for i, batch in enumerate(dm.val_dataloader()):
                if max_batches is not None and i >= max_batches:
                    return
                yield dm.on_after_batch_transfer(batch, 0)

        mse = intervention_control_mse(module.net, batches(), modes, seed)
        (job / INTERVENTIONS_FILE).write_text(json.dumps(mse, indent=2))
        results[str(job)] = mse
    return results


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m mtlfd.eval.intervention DIR [--modes ...] [--max-batches N]``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", help="a training run or multirun folder")
    parser.add_argument("--modes", nargs="+", default=list(INTERVENTIONS), choices=INTERVENTIONS)
    parser.add_argument("--max-batches", type=int, default=None)
    args = parser.parse_args(argv)
    try:
        results = run_interventions(args.root, args.modes, args.max_batches)
    except ValueError as err:
        raise SystemExit(f"mtlfd.eval.intervention: {err}") from None
    for job, mse in results.items():
        print(job, " ".join(f"{k}={v:.5f}" for k, v in mse.items()))


if __name__ == "__main__":
    main()
