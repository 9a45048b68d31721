"""The wheel carries the repository's conf/ and models/ as package data under hybridnav/_data/.

All metadata lives in pyproject.toml; this file only adds the copy step to ``build_py``, so that the top-level
``conf/`` (the Hydra apps' tree) and ``models/`` stay the one source, and a regular (non-editable) install
finds the same files (:mod:`hybridnav.resources`). An editable install reads the repository's folders.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
SHIPPED = {"conf": ("*.yaml",), "models": ("*.pt",)}  # folder -> the files it ships (recursively)


class BuildPyWithData(build_py):
    """``build_py`` plus copies of ``conf/**/*.yaml`` and ``models/*.pt`` into ``hybridnav/_data/``."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads the repository's folders
            return
        data = Path(self.build_lib) / "hybridnav" / "_data"
        shutil.rmtree(data, ignore_errors=True)  # a file deleted from conf/ or models/ leaves no stale copy
        for folder, patterns in SHIPPED.items():
            source = ROOT / folder
            if not source.is_dir():
                raise FileNotFoundError(f"{source} is missing: the wheel ships it")
            for pattern in patterns:
                for path in sorted(source.rglob(pattern)):
                    target = data / path.relative_to(ROOT)
                    self.mkpath(str(target.parent))
                    self.copy_file(str(path), str(target))


setup(cmdclass={"build_py": BuildPyWithData})
