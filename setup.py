"""Build hook (all metadata is in pyproject.toml): ship the top-level ``conf/`` inside the wheel.

The configs live at the repo's top level (``conf/``, where Hydra users expect them), outside the
``src/mtlfd`` package, so setuptools' package data cannot reach them. This ``build_py`` copies every
``conf/**/*.yaml`` to ``mtlfd/conf/`` in the build, where :func:`mtlfd.paths.config_dir` finds them
in an installed package. Editable installs skip the copy: they read the checkout's ``conf/``.
"""

from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

CONF = Path(__file__).resolve().parent / "conf"


class BuildPyWithConf(build_py):
    """``build_py`` plus the config folder as package data of ``mtlfd``."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            return
        target = Path(self.build_lib, "mtlfd", "conf")
        for file in sorted(CONF.rglob("*.yaml")):
            out = target / file.relative_to(CONF)
            self.mkpath(str(out.parent))
            self.copy_file(str(file), str(out))


setup(cmdclass={"build_py": BuildPyWithConf})
