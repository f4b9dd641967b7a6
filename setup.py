"""Build of the C core (``ftc_gym/_core``) as the extension ``ftc_gym._ftc_core``.

Everything else about the package is in ``pyproject.toml``. Flags: ``-O3``; no
``-ffast-math`` (NaN checks and bit-identity with the reference kernels need IEEE
arithmetic); ``-ffp-contract=off`` (no fused multiply-add: ``a * b + c`` rounds twice, as
in the Python source); ``-fno-math-errno`` (no errno bookkeeping; the same IEEE results);
``-fopenmp`` (the opt-in threads); nothing machine-specific.

Two build-time savings (:class:`BuildExt`): the Cython binding, which checks
arguments, moves data and builds the envs' return values (Python objects: the C API
calls dominate; at ``-O3`` the env steps measured the same, 1.85 / 2.94 against 1.84 /
2.87 us), compiles at ``-O1 -g0`` (it was 85 % of the compile time at
``-O3 -g``); and a rebuild compiles only the sources whose object file is older than the
source or a header, so ``python setup.py build_ext --inplace`` after an edit of one kernel
recompiles that one file (``make`` does this; ``pip install`` builds in a fresh directory
each time and compiles everything).
"""

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.modified import newer_group

CORE = "ftc_gym/_core"
BINDING = f"{CORE}/_ftc_core.c"
HEADERS = [
    f"{CORE}/{n}.h" for n in ("core", "filter_model", "kernels", "noise", "ziggurat", "pursuit")
]
ext = Extension(
    "ftc_gym._ftc_core",
    sources=[f"{CORE}/_ftc_core.pyx"]
    + [
        f"{CORE}/{n}.c"
        for n in (
            "core",
            "simulate",
            "sense",
            "task",
            "ekf",
            "ukf",
            "pf",
            "history",
            "recovery",
            "score",
            "pursuit",
        )
    ],
    include_dirs=[CORE, numpy.get_include()],
    define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
    depends=HEADERS,
    # OpenMP for the opt-in threads (threads=True); robots are independent, so the
    # numbers do not depend on the thread count
    extra_compile_args=[
        "-O3",
        "-std=c11",
        "-ffp-contract=off",
        "-fno-fast-math",
        "-fno-math-errno",
        "-fopenmp",
    ],
    extra_link_args=["-fopenmp"],
    libraries=["m"],
)


class BuildExt(build_ext):
    """``build_ext`` that compiles only out-of-date objects, the binding at ``-O1 -g0``."""

    def build_extension(self, ext: Extension) -> None:
        compiler = self.compiler
        compile_all = compiler.compile

        def compile_stale(sources, output_dir=None, extra_postargs=None, depends=None, **kwargs):  # noqa: ANN001, ANN003, ANN202 - distutils' signature
            objects = compiler.object_filenames(sources, output_dir=output_dir)
            for src, obj in zip(sources, objects, strict=True):
                if not (self.force or newer_group([src, *(depends or [])], obj)):
                    continue  # up to date
                args = list(extra_postargs or [])
                if src == BINDING:  # the last -O / -g wins
                    args += ["-O1", "-g0"]
                compile_all(
                    [src], output_dir=output_dir, extra_postargs=args, depends=depends, **kwargs
                )
            return objects

        compiler.compile = compile_stale
        try:
            super().build_extension(ext)
        finally:
            del compiler.compile  # back to the class's method


setup(ext_modules=cythonize([ext], language_level=3), cmdclass={"build_ext": BuildExt})
