"""Small file helpers shared by the stages: atomic outputs, and hashes and the import graph of the
package's own source (for code versions and the dictionary's provenance)."""

from __future__ import annotations

import ast
import contextlib
import functools
import hashlib
import os
import shutil
from collections.abc import Iterator
from importlib import resources
from pathlib import Path

__all__ = ["atomic_output", "module_source", "import_closure", "source_hash"]


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling path (same suffix); rename it onto ``path`` only if the block succeeds,
    so an interrupted or failing writer leaves nothing behind. The block may write a file or build a
    directory there; a directory replaces the previous one at ``path`` whole."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.partial-{os.getpid()}{path.suffix}")
    _remove(tmp)  # left by an earlier process of the same pid
    try:
        yield tmp
        if tmp.is_dir() and path.is_dir():
            shutil.rmtree(path)
        os.replace(tmp, path)
    finally:
        _remove(tmp)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def _module_file(name: str):
    """The source of ``stepedge.<name>`` (a dotted name below the package), module or package."""
    parts = name.split(".")
    base = resources.files("stepedge").joinpath(*parts[:-1]) if len(parts) > 1 else resources.files("stepedge")
    mod = base.joinpath(f"{parts[-1]}.py")
    if mod.is_file():
        return mod
    pkg = base.joinpath(parts[-1], "__init__.py")
    return pkg if pkg.is_file() else None


def module_source(name: str) -> bytes | None:
    """Source bytes of ``stepedge.<name>``, or None if there is no such module."""
    res = _module_file(name)
    return None if res is None else res.read_bytes()


def _is_type_checking(node: ast.AST) -> bool:
    """``if TYPE_CHECKING:`` (or ``typing.TYPE_CHECKING``): a block that never runs."""
    if not isinstance(node, ast.If):
        return False
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


#: What holds statements (an import is one): statements themselves, ``except`` clauses and ``case``
#: blocks. An expression holds none (a lambda's body is an expression).
_HOLDS_STATEMENTS = (ast.stmt, ast.excepthandler, ast.match_case)


def _executed_statements(tree: ast.AST) -> Iterator[ast.AST]:
    """Every statement of a module except those under ``if TYPE_CHECKING:``."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if _is_type_checking(node):
            todo.extend(node.orelse)
            continue
        todo.extend(n for n in ast.iter_child_nodes(node) if isinstance(n, _HOLDS_STATEMENTS))


@functools.cache
def _import_statements(source: bytes) -> tuple[tuple[int, str | None, tuple[str, ...]], ...]:
    """``(level, module, names)`` of every import statement of a module's source that runs (not those
    under ``if TYPE_CHECKING:``): ``level`` -1 for ``import a, b`` (``names`` the modules), else that of
    ``from <module> import <names>``. A pure function of the source, parsed once per process: a
    workflow computes the import closures of a dozen rules' modules, which share most of their modules."""
    out = []
    for node in _executed_statements(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.append((-1, None, tuple(a.name for a in node.names)))
        elif isinstance(node, ast.ImportFrom):
            out.append((node.level, node.module, tuple(a.name for a in node.names)))
    return tuple(out)


def _imports(name: str, source: bytes, module_file=_module_file) -> set[str]:
    """The ``stepedge`` modules a module imports anywhere in its body that runs (function-local imports
    too; not those under ``if TYPE_CHECKING:``, which only annotate); ``module_file`` finds a module's
    source (:func:`_module_file`)."""
    is_pkg = module_file(name) is not None and module_file(name).name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out: set[str] = set()
    for level, module, names in _import_statements(source):
        if level < 0:
            out |= {n[len("stepedge.") :] for n in names if n.startswith("stepedge.")}
            continue
        if level:
            up = package.split(".") if package else []
            up = up[: len(up) - (level - 1)] if level > 1 else up
            mod = ".".join(up + ([module] if module else []))
        elif module == "stepedge" or (module or "").startswith("stepedge."):
            mod = module[len("stepedge.") :] if module != "stepedge" else ""
        else:
            continue
        for n in names:  # "from stepedge import fit" names a module; "from stepedge.fit.search import x" not
            sub = f"{mod}.{n}" if mod else n
            out.add(sub if module_file(sub) is not None else mod)
    out.discard("")
    return {m for m in out if module_file(m) is not None}


def import_closure(*modules: str) -> tuple[str, ...]:
    """The named ``stepedge`` modules and every ``stepedge`` module they import, directly or not
    (dotted names below the package, sorted)."""
    module_file = functools.cache(_module_file)  # for this closure: its modules are looked up many times
    seen: set[str] = set()
    todo = [m[len("stepedge.") :] if m.startswith("stepedge.") else m for m in modules]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        res = module_file(name)
        if res is None:
            raise ValueError(f"stepedge.{name}: no such module")
        src = res.read_bytes()
        seen.add(name)
        # a module's package runs its __init__ on import
        parent = name.rpartition(".")[0]
        if parent:
            todo.append(parent)
        todo.extend(_imports(name, src, module_file) - seen)
    return tuple(sorted(seen))


def source_hash(*modules: str) -> str:
    """SHA-256 over the source of the named ``stepedge`` modules (in sorted order)."""
    h = hashlib.sha256()
    for name in sorted(set(modules)):
        src = module_source(name)
        if src is None:
            raise ValueError(f"stepedge.{name}: no such module")
        h.update(name.encode() + b"\0" + src + b"\0")
    return h.hexdigest()
