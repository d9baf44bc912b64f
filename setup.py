"""Builds flexarm_core.integrator (Cython in pure Python mode) into a C extension.

The extension is optional: without a C compiler the install still succeeds and the same
source runs as plain Python (much slower; flexarm_core.integrator warns when imported).
"""

from Cython.Build import cythonize
from setuptools import Extension, setup

setup(ext_modules=cythonize(
    [Extension("flexarm_core.integrator", ["flexarm_core/integrator.py"],
               extra_compile_args=["-O3"], optional=True)],
    language_level=3))
