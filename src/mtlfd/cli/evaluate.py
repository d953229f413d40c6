"""``mtlfd-evaluate``: drive a policy closed-loop on a benchmark suite and score it (Hydra).

    mtlfd-evaluate                                        # the expert on the tiny suite
    mtlfd-evaluate checkpoint=outputs/train/runs/<time>/checkpoints/best.ckpt suite=town workers=2
    mtlfd-evaluate checkpoint=... video=true              # + an overlay clip of the first episode(s)
    mtlfd-evaluate export=<folder written by mtlfd-export>   # an exported policy (onnxruntime / jit)
    mtlfd-evaluate checkpoint=... intervention=gt         # ground-truth labels feed the control path

The work is :func:`mtlfd.eval.evaluate.evaluate` (results, run-folder copies); this module adds
Hydra, plugin loading and the printed table.
"""

from __future__ import annotations

from omegaconf import DictConfig

from mtlfd.cli.errors import checking, hydra_cli


def task(cfg: DictConfig) -> float:
    """Evaluates; prints the table and where the results are; returns the mean driving score.

    A bad suite, checkpoint, worker count or path is one sentence with exit code 2
    (:mod:`mtlfd.cli.errors`).
    """
    from mtlfd.eval.evaluate import evaluate
    from mtlfd.plugins import load_all

    load_all()  # built-in suites and sim components, then plugins (e.g. a checkpoint's fusion)
    with checking():
        results = evaluate(cfg)
    print(results["paths"]["markdown"].read_text())
    for key, value in results["paths"].items():
        print(f"{key}: {value}")
    return float(results["aggregate"][-1]["driving_score"]["mean"])


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``mtlfd-evaluate [overrides] [--debug]``); plugins load here, not at import."""
    hydra_cli("mtlfd-evaluate", "evaluate", task, argv)


if __name__ == "__main__":
    main()
