"""Evaluate a policy on seeded worlds: ``python eval.py policy=astar_replan eval.episodes=200``.

The same app as the ``hybridnav-eval`` command: :func:`hybridnav.apps.eval.main` (docs/evaluation.md).
"""

from hybridnav.apps.eval import main

if __name__ == "__main__":
    main()
