"""Build of the C core (``ftc_gym/_core``) as the extension ``ftc_gym._ftc_core``.

Everything else about the package is in ``pyproject.toml``. Flags: ``-O3``; no
``-ffast-math`` (NaN checks and bit-identity with the reference kernels need IEEE
arithmetic); ``-ffp-contract=off`` (no fused multiply-add: ``a * b + c`` rounds twice, as
in the Python source); ``-fno-math-errno`` (no errno bookkeeping; the same IEEE results);
``-fopenmp`` (the opt-in threads); nothing machine-specific.
"""

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup

CORE = "ftc_gym/_core"
ext = Extension(
    "ftc_gym._ftc_core",
    sources=[f"{CORE}/_ftc_core.pyx"]
    + [f"{CORE}/{n}.c" for n in ("core", "simulate", "sense", "task", "ekf", "score", "pursuit")],
    include_dirs=[CORE, numpy.get_include()],
    define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
    depends=[f"{CORE}/{n}.h" for n in ("core", "kernels", "noise", "ziggurat", "pursuit")],
    # OpenMP for the opt-in threads (threads=True); robots are independent, so the
    # numbers do not depend on the thread count
    extra_compile_args=["-O3", "-std=c11", "-ffp-contract=off", "-fno-fast-math",
                        "-fno-math-errno", "-fopenmp"],
    extra_link_args=["-fopenmp"],
    libraries=["m"],
)

setup(ext_modules=cythonize([ext], language_level=3))
