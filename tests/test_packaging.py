"""What an install carries: the agents' data folders, ``py.typed`` and plain ``--help``."""

from __future__ import annotations

import pytest

import ftc_gym


def test_every_data_folder_of_agents_is_installed() -> None:
    """A non-editable install must carry the zoo files and the shipped policies."""
    from pathlib import Path as FsPath

    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    root = FsPath(__file__).resolve().parent.parent
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    for folder in ("shipped", "shipped_truth", "zoo"):
        pkg = f"ftc_gym.agents.{folder}"
        assert pkg in cfg["packages"], pkg
        files = {f.suffix for f in (root / "agents" / folder).iterdir() if f.is_file()}
        patterns = {pat.lstrip("*") for pat in cfg["package-data"][pkg]}
        assert files <= patterns, (pkg, files, patterns)


def test_py_typed_and_plain_help(capsys) -> None:  # noqa: ANN001
    from pathlib import Path as FsPath

    from ftc_gym.cli import main

    assert (FsPath(ftc_gym.__file__).parent / "py.typed").is_file()
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "``" not in capsys.readouterr().out
