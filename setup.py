"""Package discovery only; everything else about the distribution is in pyproject.toml.

Three source folders install as one import namespace: ``neurotrack/`` as
``neurotrack``, ``service/`` as ``neurotrack.service`` and ``sim/`` as
``neurotrack.sim``, so they cannot collide with other distributions' top-level
``service`` or ``sim``. setuptools' declarative ``packages.find`` cannot put a
folder's packages under a prefix, so they are found here, at build time: a new
sub-package folder needs no entry anywhere. Folders without an ``__init__.py``
(``data/``) are found as namespace packages, so their files ship as package data.
"""

from setuptools import find_namespace_packages, setup

ROOTS = {"neurotrack": "neurotrack", "neurotrack.service": "service", "neurotrack.sim": "sim"}


def _packages() -> list[str]:
    found: list[str] = []
    for name, folder in ROOTS.items():
        subs = find_namespace_packages(folder, exclude=["*__pycache__*"])
        found += [name, *(f"{name}.{sub}" for sub in subs)]
    return found


setup(packages=_packages(), package_dir=ROOTS)
