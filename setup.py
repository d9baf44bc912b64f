"""Builds flexarm_core.integrator (Cython in pure Python mode) into a C extension.

The extension is optional: without a C compiler the install still succeeds and the same
source runs as plain Python (much slower; flexarm_core.integrator warns when imported).
"""

from Cython.Build import cythonize
from setuptools import Extension, setup

# No auto-vectorisation: the integrator's loops run over a few coordinates, where a
# vectorised loop's run-time checks and remainder cost more than it saves (the arm's kernel
# takes about 10 % fewer instructions without it; the others the same).
extensions = cythonize(
    [Extension("flexarm_core.integrator", ["flexarm_core/integrator.py"],
               extra_compile_args=["-O3", "-fno-tree-vectorize"])],
    language_level=3)
for extension in extensions:
    extension.optional = True  # (cythonize does not carry this over from its input)

setup(ext_modules=extensions)
