"""Only one job beyond pyproject.toml: put the FMU sources and the scenarios into the wheel.

They live at the top of the checkout (fmus/, scenarios/), outside the package, so that users find
and edit them there; a wheel carries copies as pvi_cosim/_fmus and pvi_cosim/_scenarios
(pvi_cosim.core.resources looks there first). An editable install reads the checkout directly.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SHIPPED = {"fmus": "_fmus", "scenarios": "_scenarios"}


class BuildPyWithShippedTrees(build_py):
    def run(self) -> None:
        super().run()
        root = Path(__file__).resolve().parent
        for source, target in SHIPPED.items():
            dest = Path(self.build_lib) / "pvi_cosim" / target
            shutil.rmtree(dest, ignore_errors=True)
            shutil.copytree(root / source, dest, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "build"))


setup(cmdclass={"build_py": BuildPyWithShippedTrees})
