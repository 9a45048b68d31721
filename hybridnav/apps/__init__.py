"""The Hydra apps: ``hybridnav-train`` / ``python train.py`` and ``hybridnav-eval`` / ``python eval.py``.

Each module holds one app's ``main`` (the console entry point; the repository's ``train.py`` and ``eval.py``
call the same function). The apps compose the shipped config tree (:mod:`hybridnav.resources`), so they run
from a clone, an editable install or a regular install, in any working directory.
"""
