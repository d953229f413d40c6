"""Train the MT-LfD network: ``python train.py fusion=attention aux=full`` (see docs/training.md).

A thin wrapper: the ``@hydra.main`` function lives in :mod:`mtlfd.cli.train` (also ``mtlfd-train``),
so Hydra's launcher workers can import it.
"""

from mtlfd.cli.train import main

if __name__ == "__main__":
    main()
