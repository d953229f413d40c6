"""``mtlfd-dagger``: DAgger with the privileged expert, one command (Hydra, ``conf/dagger.yaml``).

    mtlfd-dagger                                  # tiny town, small CNN: BC, then 3 DAgger iterations
    mtlfd-dagger experiment=drive_cpu             # the CPU recipe
    mtlfd-dagger hydra.run.dir=<run folder>       # resume a killed run

See :mod:`mtlfd.dagger.loop` for what each iteration does and what lands in the run folder.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from mtlfd.cli.errors import checking, hydra_cli


def preflight(cfg: DictConfig) -> None:
    """Every check that can fail on bad input, before any generation, training or rollout.

    Raises:
        ValueError / KeyError / FileNotFoundError: one sentence (dagger settings, train config,
            suite, a start checkpoint that cannot drive the demonstrations' camera).
    """
    from mtlfd.dagger.loop import DaggerConfig, traffic_share_cells
    from mtlfd.dagger.select import compose_suites
    from mtlfd.plugins import load_all
    from mtlfd.registries import SUITES
    from mtlfd.training.train import validate_config

    load_all()
    settings = DaggerConfig.from_mapping(OmegaConf.to_container(cfg.dagger, resolve=True))
    validate_config(cfg)
    sim = OmegaConf.to_container(cfg.sim, resolve=True)
    suite = SUITES.build(OmegaConf.to_container(cfg.suite, resolve=True), sim=sim)
    if len(suite) == 0:
        raise ValueError(f"suite '{suite.name}' has no episodes")
    traffic_share_cells(settings.traffic_share, suite)
    if settings.select is not None:
        for name, composed in compose_suites(settings.select).items():
            if len(SUITES.build(composed["suite"], sim=composed["sim"])) == 0:
                raise ValueError(f"dagger.select.suites.{name} has no episodes")
    if settings.start:
        history = int(cfg.data.history) if settings.mode == "finetune" else None
        check_start_checkpoint(settings.start, sim["sensors"]["rgb"], history)


def check_start_checkpoint(checkpoint: str, camera: Mapping[str, Any], history: int | None = None) -> None:
    """A start checkpoint must have been trained on what the rollouts record: the camera
    ``sim.sensors.rgb`` (size, FOV), this dataset schema and its affordance columns, since training
    continues from it on the aggregate; with ``history`` (``dagger.mode=finetune``, where the next
    iteration starts from its weights) also on windows of ``data.history`` frames.

    Raises:
        CheckpointError: an unreadable checkpoint, or the first mismatch in one sentence.
    """
    from mtlfd.data.schema import SCHEMA_VERSION
    from mtlfd.data.spec import DataSpec
    from mtlfd.eval.policy import CheckpointError, load_checkpoint
    from mtlfd.names import AFFORDANCES

    trained = DataSpec.from_dict(load_checkpoint(checkpoint)["hyper_parameters"].get("data_spec"))
    recorded = replace(
        DataSpec.from_camera(camera), history=history, affordances=AFFORDANCES, schema_version=SCHEMA_VERSION
    )
    problem = trained.mismatch(recorded, f"dagger.start={checkpoint}", "the rollouts")
    if problem:
        raise CheckpointError(f"{problem} (they record sim.sensors.rgb in this mtlfd's dataset schema)")


def shipped_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The row of the iteration the run ships (``RUN/policy.ckpt``)."""
    return next(r for r in rows if r.get("shipped"))


def headline(rows: list[dict[str, Any]], run: Path) -> str:
    """One line: the shipped iteration's success next to the expert's on the same episodes, how it was
    chosen, and the report."""
    import json

    from mtlfd.dagger.report import expert_counts

    expert = json.loads((run / "expert_eval" / "closed_loop.json").read_text())
    wins, n = expert_counts(expert)
    row = shipped_row(rows)
    picked = ""
    if row.get("selection_episodes"):
        scored = [r["iteration"] for r in rows if r.get("selection_episodes")]
        picked = (
            f" (picked from iterations {scored[0]}-{scored[-1]} by "
            f"{row['selection_successes']}/{row['selection_episodes']} on the selection suites)"
        )
    return (
        f"mtlfd-dagger: policy (iteration {row['iteration']}) succeeded "
        f"{row['successes']}/{row['episodes']}, "
        f"the expert {wins}/{n} on the same episodes; "
        f"route completion {row['route_completion']:.2f}{picked}; "
        f"policy: {run / 'policy.ckpt'}; report: {run / 'iterations.md'}"
    )


def task(cfg: DictConfig) -> float:
    """Checks everything (bad input: one sentence, exit code 2), runs or resumes the loop, prints the
    headline; returns the shipped iteration's success rate."""
    from mtlfd.dagger.loop import DaggerRun

    with checking():
        preflight(cfg)
    run = Path(HydraConfig.get().runtime.output_dir)
    rows = DaggerRun(cfg, run, progress=bool(cfg.trainer.get("enable_progress_bar", True)))()
    print(headline(rows, run))
    return float(shipped_row(rows)["success"])


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``mtlfd-dagger [overrides] [--debug]``)."""
    hydra_cli("mtlfd-dagger", "dagger", task, argv)


if __name__ == "__main__":
    main()
