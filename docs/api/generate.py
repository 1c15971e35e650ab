"""Write the API reference: one page per public module, over every name in its ``__all__``.

``docs/conf.py`` runs :func:`write_pages` before Sphinx reads the sources, so the reference
always matches the code: a name added to a module's ``__all__`` gets its entry on the next
build, and a public module (a package, or a module directly under ``pm_birl``, whose name
has no leading underscore) gets its page. The pages go to ``docs/api/generated/``, which is
git-ignored.

Each object is documented in full once, under its shortest public name (``pm_birl.fit``
rather than ``pm_birl.fitting.fit``; a tie goes to the first in :data:`PUBLIC_MODULES`'
order); every other module that exports it links to that entry. Run as a script to list the
pages and the number of names each documents.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import sys
from pathlib import Path
from types import ModuleType

PACKAGE = "pm_birl"
HERE = Path(__file__).resolve().parent
OUT = HERE / "generated"


def public_modules() -> list[str]:
    """``pm_birl``, each public subpackage (any depth) and each public module under it.

    Returns
    -------
    list of str
        Dotted module names, the package first, then in alphabetical order. A module is
        public when no part of its name starts with an underscore and it is a package or
        sits directly under ``pm_birl`` (the modules inside a subpackage are its
        implementation: their public names are re-exported by the subpackage).
    """
    package = importlib.import_module(PACKAGE)
    names = []
    for info in pkgutil.walk_packages(package.__path__, prefix=f"{PACKAGE}."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts):
            continue
        if info.ispkg or len(parts) == 2:
            names.append(info.name)
    return [PACKAGE, *sorted(names)]


PUBLIC_MODULES = public_modules()


def _exports(module: ModuleType) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is None:
        raise RuntimeError(
            f"{module.__name__} is a public module without __all__: declare its public names"
        )
    return list(names)


def _kind(obj: object) -> str:
    """The autodoc directive for an exported object."""
    if inspect.ismodule(obj):
        return "module"
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if inspect.isroutine(obj) or callable(getattr(obj, "py_func", None)):
        return "function"
    return "data"


def _key(name: str, obj: object) -> tuple[str, int]:
    # data constants may be small interned values shared by unrelated names: key on both
    return (name, id(obj))


def canonical_names() -> dict[tuple[str, int], str]:
    """Each exported object -> the full name under which it is documented."""
    home: dict[tuple[str, int], str] = {}
    for modname in sorted(PUBLIC_MODULES, key=lambda m: (m.count("."), PUBLIC_MODULES.index(m))):
        module = importlib.import_module(modname)
        for name in _exports(module):
            obj = getattr(module, name)
            if inspect.ismodule(obj):
                continue
            home.setdefault(_key(name, obj), f"{modname}.{name}")
    return home


def _title(text: str, char: str = "=") -> str:
    return f"{text}\n{char * len(text)}\n"


def module_page(modname: str, home: dict[tuple[str, int], str]) -> tuple[str, int]:
    """The reStructuredText of one module's page and the number of names it documents."""
    module = importlib.import_module(modname)
    here, elsewhere, submodules = [], [], []
    for name in _exports(module):
        obj = getattr(module, name)
        if inspect.ismodule(obj):
            submodules.append(obj.__name__)
        elif home[_key(name, obj)] == f"{modname}.{name}":
            here.append((name, _kind(obj)))
        else:
            elsewhere.append((name, home[_key(name, obj)]))

    lines = [
        _title(f"``{modname}``"),
        f".. automodule:: {modname}",
        "   :no-members:",
        "",
        f".. currentmodule:: {modname}",
        "",
    ]
    if here:
        lines += [".. autosummary::", ""]
        lines += [f"   {name}" for name, _ in here]
        lines.append("")
    if elsewhere:
        lines += ["Also exported here, documented under their shorter names:", ""]
        lines += [f"- ``{name}``: :py:obj:`{target}`" for name, target in elsewhere]
        lines.append("")
    if submodules:
        lines += ["Subpackages:", ""]
        lines += [f"- :py:mod:`{sub}`" for sub in submodules]
        lines.append("")
    for name, kind in here:
        lines.append(f".. auto{kind}:: {name}")
        if kind in ("class", "exception"):
            lines += ["   :members:", "   :show-inheritance:"]
        if kind == "data":
            lines.append("   :no-value:")
        lines.append("")
    return "\n".join(lines), len(here)


def write_pages(out: Path = OUT) -> dict[str, int]:
    """Write ``out/<module>.rst`` for every public module.

    Parameters
    ----------
    out : Path
        The folder to (re)write; files of modules that no longer exist are removed.

    Returns
    -------
    dict of str to int
        Module name -> number of names documented on its page.
    """
    out.mkdir(parents=True, exist_ok=True)
    home = canonical_names()
    counts = {}
    wanted = set()
    for modname in PUBLIC_MODULES:
        text, counts[modname] = module_page(modname, home)
        path = out / f"{modname}.rst"
        wanted.add(path.name)
        if not path.exists() or path.read_text() != text:  # unchanged pages stay unread
            path.write_text(text)
    for stale in out.glob("*.rst"):
        if stale.name not in wanted:
            stale.unlink()
    return counts


if __name__ == "__main__":
    for mod, n in write_pages().items():
        sys.stdout.write(f"{mod}: {n}\n")
