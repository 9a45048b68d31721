"""Train a local planner: ``python train.py [group=option ...] [key=value ...]`` (docs/training.md).

The same app as the ``hybridnav-train`` command: :func:`hybridnav.apps.train.main`.
"""

from hybridnav.apps.train import main

if __name__ == "__main__":
    main()
