"""Ship the repository's ``scenarios/`` and ``studies/`` inside the package, as
``twrctl/examples/`` (``twrctl examples``; ``example:NAME`` on any command).

Everything else is in pyproject.toml. The example files stay where the repository keeps
them (tests, studies and docs name them there); the wheel gets a copy. An editable
install needs none: :mod:`twrctl.io.schema.examples` finds the checkout's own folders.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

EXAMPLES = ("scenarios", "studies")


class build_py_with_examples(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        here = Path(__file__).resolve().parent
        dest = Path(self.build_lib) / "twrctl" / "examples"
        for folder in EXAMPLES:
            for src in sorted((here / folder).rglob("*.yaml")):
                target = dest / src.relative_to(here)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(src, target)


setup(cmdclass={"build_py": build_py_with_examples})
