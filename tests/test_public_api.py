"""The public surface: one home per public name, __all__ everywhere, no attribute shadowing a module, docstrings."""

import ast
import importlib
import inspect
from pathlib import Path

import pytest

import warp_cloth as wc

ROOT = Path(__file__).resolve().parent.parent
# The one documented second path (see wc's docstring): robots stands alone and raises it, users catch it from wc.
DELIBERATE = {"UnreachableTarget": {"warp_cloth.UnreachableTarget", "warp_cloth.robots.UnreachableTarget"}}


def module_names() -> list:
    """Every module of the installed package: warp_cloth/ (with vision/), robots/ and kernels/, by dotted name."""
    names = []
    for folder, prefix in ((ROOT / "warp_cloth", "warp_cloth"), (ROOT / "robots", "warp_cloth.robots"),
                           (ROOT / "kernels", "warp_cloth.kernels")):
        for path in sorted(folder.rglob("*.py")):
            parts = path.relative_to(folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            names.append(".".join((prefix, *parts)))
    return names


def is_public(name: str) -> bool:
    return not any(part.startswith("_") for part in name.split("."))


def public_paths() -> dict:
    """id(object) -> the public dotted paths that export it: wc.__all__ and each public module's __all__."""
    paths = {}
    exported = [("warp_cloth", wc, name) for name in wc.__all__]
    exported += [(module.__name__, module, name) for module in wc._PUBLIC_MODULES for name in module.__all__]
    for owner, module, name in exported:
        value = getattr(module, name)
        if isinstance(value, (bool, int, float, str, type(None))):  # equal constants may share one object
            continue
        paths.setdefault(id(value), set()).add(f"{owner}.{name}")
    return paths


@pytest.mark.parametrize("name", [n for n in module_names() if not n.startswith("warp_cloth.kernels")])
def test_every_module_declares_all_and_every_listed_name_exists(name):
    module = importlib.import_module(name)
    if not is_public(name):
        return
    assert isinstance(getattr(module, "__all__", None), (list, tuple)), f"{name} declares no __all__"
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ lists names it does not have: {missing}"
    assert len(set(module.__all__)) == len(module.__all__), f"{name}.__all__ lists a name twice"


def test_no_public_object_has_two_public_paths():
    twice = {frozenset(p) for p in public_paths().values() if len(p) > 1}
    assert twice == {frozenset(p) for p in DELIBERATE.values()}, sorted(map(sorted, twice))


def test_the_top_level_exports_names_and_the_public_modules_are_documented():
    assert not [n for n in wc.__all__ if inspect.ismodule(getattr(wc, n))], "wc.__all__ lists modules"
    for module in wc._PUBLIC_MODULES:
        short = module.__name__.rsplit(".", 1)[1]
        assert getattr(wc, short) is module
        assert f"``{short}``" in wc.__doc__, f"wc's docstring table misses the public module {short}"
    # Internals stay out of every __all__.
    for module in [wc, *wc._PUBLIC_MODULES]:
        assert not [n for n in module.__all__ if n.startswith("_")]


def test_no_attribute_shadows_a_submodule():
    for name in module_names():
        package, _, leaf = name.rpartition(".")
        if not package:
            continue
        module = importlib.import_module(name)
        parent = importlib.import_module(package)
        assert getattr(parent, leaf) is module, f"{package}.{leaf} is {getattr(parent, leaf)!r}, not the module"
    assert inspect.isfunction(wc.search) and wc.search.__module__ == "warp_cloth.grasp_search"


LIBRARY_FILES = sorted(p.relative_to(ROOT).as_posix() for folder in ("warp_cloth", "robots", "kernels", "benchmarks")
                       for p in (ROOT / folder).rglob("*.py"))


@pytest.mark.parametrize("path", LIBRARY_FILES)
def test_every_module_starts_with_a_docstring(path):
    tree = ast.parse((ROOT / path).read_text())
    assert (ast.get_docstring(tree) or "").strip(), f"{path} has no module docstring"


def test_every_subpackage_is_installed():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    package = ROOT / "warp_cloth"
    found = {"warp_cloth", "warp_cloth.kernels", "warp_cloth.robots"}
    found |= {".".join(("warp_cloth", *init.parent.relative_to(package).parts)) for init in package.rglob("__init__.py")
              if init.parent != package}
    assert found <= listed, f"pyproject.toml's [tool.setuptools] packages lacks {sorted(found - listed)}"


def test_set_verbose_is_a_top_level_name():
    assert "set_verbose" in wc.__all__ and wc.set_verbose.__module__ == "warp_cloth._output"
    assert inspect.signature(wc.set_verbose).parameters["verbose"].default is True
