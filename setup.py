"""Build step for the one C extension: :mod:`pbd_bt.tree.libyaml_compose` (Cython over libyaml,
the fast strict reader of tree files). Everything else is in pyproject.toml."""

from Cython.Build import cythonize
from setuptools import Extension, setup

setup(ext_modules=cythonize(
    [Extension("pbd_bt.tree.libyaml_compose", ["pbd_bt/tree/libyaml_compose.pyx"],
               libraries=["yaml"])],
    compiler_directives={"language_level": "3"}, quiet=True))
