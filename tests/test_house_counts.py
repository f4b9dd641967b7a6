"""The counters of ``benchmarks/house_counts.py`` on small synthetic sources."""

from __future__ import annotations

import importlib.util
from pathlib import Path

_spec = importlib.util.spec_from_file_location(
    "house_counts", Path(__file__).parents[1] / "benchmarks" / "house_counts.py"
)
assert _spec is not None and _spec.loader is not None
house_counts = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(house_counts)


def py_function(name: str, lines: int, indent: str = "") -> str:
    """A function of exactly ``lines`` lines (its ``def`` line included)."""
    body = "".join(f"{indent}    x{k} = {k}\n" for k in range(lines - 1))
    return f"{indent}def {name}() -> None:\n{body}"


def c_function(name: str, lines: int) -> str:
    """A C function of exactly ``lines`` lines, from its name's line to its ``}``, with
    braces in a comment, a string and a character literal that must not count."""
    body = ["    /* { not a brace } */", '    const char *s = "}{";', "    char c = '{';"]
    body += [f"    x += {k};" for k in range(lines - 3 - len(body))]
    return "\n".join([f"static int {name}(int x,", "             int y) {", *body, "}"]) + "\n"


def test_python_functions_over_the_limit_are_counted(tmp_path: Path) -> None:
    src = py_function("long", 90) + "\n\nclass C:\n" + py_function("short", 50, "    ")
    assert house_counts.python_functions(src) == [("long", 90), ("C.short", 50)]
    (tmp_path / "ftc_gym").mkdir()
    (tmp_path / "agents").mkdir()
    (tmp_path / "ftc_gym" / "a.py").write_text(src)
    (tmp_path / "agents" / "b.py").write_text(py_function("eighty", 80) + py_function("x", 81))
    longs = house_counts.long_python_functions(tmp_path)
    assert longs == [
        house_counts.Long("long", "ftc_gym/a.py", 90),
        house_counts.Long("x", "agents/b.py", 81),
    ]


def test_c_functions_over_the_limit_are_counted(tmp_path: Path) -> None:
    src = (
        "#include <math.h>\n#define BLOCK { 1, 2 }\n"
        "typedef struct pair { int a; int b; } pair;\n"
        "static const int table[2] = {1, 2};\n"
        + c_function("long_one", 120)
        + "int prototype(int x);\n"
        + c_function("short_one", 50)
    )
    assert house_counts.c_functions(src) == [("long_one", 120), ("short_one", 50)]
    core = tmp_path / "ftc_gym" / "_core"
    core.mkdir(parents=True)
    (core / "k.c").write_text(src)
    (core / "_ftc_core.c").write_text(c_function("generated", 500))  # a build product
    (core / "k.h").write_text(c_function("in_header", 101))
    longs = house_counts.long_c_functions(tmp_path)
    assert longs == [
        house_counts.Long("long_one", "ftc_gym/_core/k.c", 120),
        house_counts.Long("in_header", "ftc_gym/_core/k.h", 101),
    ]


def test_readme_lines(tmp_path: Path) -> None:
    (tmp_path / "README.md").write_text("# x\n\ntext\n")
    assert house_counts.readme_lines(tmp_path) == 3


_PYX = """
cdef int64_t _run(const ftc_pipeline *pl) except -2:
    return ftc_pipeline_step(pl)


cdef object _step_actions(pl, actions):
    return _run(pl)


cdef dict _info(o):
    cdef dict info = _PyDict_NewPresized(4)
    return info


cdef class Batch:
    def step_actions(self, actions):
        return _step_actions(&self.stages, actions)


cdef class Stepper:
    def step(self, action):
        _run(&self.stages)
        return _info(self)
"""


def _tree(tmp_path: Path, pyx: str, vector: str, env_info: str = "") -> Path:
    files = {
        "ftc_gym/_core/_ftc_core.pyx": pyx,
        "ftc_gym/env.py": f"def step(self, a):\n    return self._stepper.step(a)\n{env_info}",
        "ftc_gym/estimation/wrapper.py": "def step(self, a):\n    return self.env.step(a)\n",
        "ftc_gym/vector.py": vector,
        "ftc_gym/estimation/localization.py": "def advance(self, a):\n    return 0\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


def test_step_paths_follow_each_env_to_the_c_step(tmp_path: Path) -> None:
    one = "def step(self, a):\n    return self._sim.batch.step_actions(a)\n"
    root = _tree(tmp_path, _PYX, one)
    assert house_counts.step_paths(root) == {
        "single env": ["Stepper.step"],
        "vector env": ["_step_actions"],
    }
    # a second binding method with its own call of the C step is a second path
    pyx = _PYX + "\n    def step_actions(self, actions):\n        return _run(&self.stages)\n"
    (tmp_path / "ftc_gym/_core/_ftc_core.pyx").write_text(pyx)
    assert house_counts.step_paths(root)["vector env"] == ["Stepper.step_actions", "_step_actions"]


def test_info_builders_count_every_new_info_dict(tmp_path: Path) -> None:
    vector = "def step(self, a):\n    return self._sim.batch.step_actions(a)\n"
    root = _tree(tmp_path, _PYX, vector)
    assert house_counts.info_builders(root) == ["ftc_gym/_core/_ftc_core.pyx:_info"]
    copy = "\n\ndef _info(self):\n    info = {'state': self.state}\n    return info\n"
    root = _tree(tmp_path, _PYX, vector, env_info=copy)
    assert house_counts.info_builders(root) == [
        "ftc_gym/_core/_ftc_core.pyx:_info",
        "ftc_gym/env.py:_info",
    ]
