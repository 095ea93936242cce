"""The build's one step that pyproject.toml cannot declare: a wheel carries the shipped Hydra configs.

They live once, in the checkout's top-level conf/, where a checkout reads them (PYTHONPATH=src or an editable
install; aermani.config_files); a built wheel gets a copy under aermani/conf/, where the installed commands find
them from any folder. Why a copy at build time rather than a package-dir mapping: docs/decisions.md, "Configs
without a link".
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

CONF = Path(__file__).resolve().parent / "conf"


class BuildPyWithConfigs(build_py):
    """build_py, then conf/*.yaml (every group, nested ones too) copied into the built package."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads the checkout's conf/ itself
            return
        target = Path(self.build_lib) / "aermani" / "conf"
        shutil.rmtree(target, ignore_errors=True)
        for path in sorted(CONF.rglob("*.yaml")):
            dest = target / path.relative_to(CONF)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(path, dest)


setup(cmdclass={"build_py": BuildPyWithConfigs})
