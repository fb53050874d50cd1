"""Packaging is declared in pyproject.toml alone: its explicit package list is every package
on disk plus the two shipped data folders, which exist where it maps them."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_package_list_is_every_package_on_disk_and_the_shipped_folders() -> None:
    tomllib = pytest.importorskip("tomllib")
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for init in (ROOT / "grasp_studio").rglob("__init__.py")
    }
    mapped = setuptools["package-dir"]
    assert set(setuptools["packages"]) == on_disk | set(mapped)
    for package, folder in mapped.items():
        patterns = setuptools["package-data"][package]
        assert any(any((ROOT / folder).glob(p)) for p in patterns), (package, folder)
    assert not (ROOT / "setup.py").exists()
