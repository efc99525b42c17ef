"""The package's shape, read statically from its source (``ast``, nothing imported): no circle of
imports, counting imports at any level (a function-level import that breaks a circle at run time is
still a circle); every name imported from the module that defines it (one import path per name;
``vnhost.registers`` is the one package whose ``__init__`` is its interface, declared by ``__all__``);
and only the product under ``vnhost/``: the harnesses of tests and benchmarks live beside the tests."""

import ast
import functools
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "vnhost")


def _name(path):
    parts = os.path.relpath(path, ROOT)[:-3].split(os.sep)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _sources(*folders):
    for folder in folders:
        for directory, _, names in os.walk(os.path.join(ROOT, folder)):
            for name in sorted(names):
                if name.endswith(".py"):
                    yield os.path.join(directory, name)


MODULES = {_name(path): path for path in _sources("vnhost")}


@functools.lru_cache(maxsize=None)
def _tree(path):
    with open(path) as f:
        return ast.parse(f.read(), path)


def _source_of(module, path, node):
    """The module an ``ImportFrom`` names, absolute (``module`` None outside the package)."""
    if not node.level:
        return node.module
    base = module.split(".") if path.endswith("__init__.py") else module.split(".")[:-1]
    base = base[:len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module, path, top_only=False):
    """(line, imported module, name or None) for every import in the file, at any level (or only
    those run when the module is imported: outside functions)."""
    for node in (_top_level(_tree(path)) if top_only else ast.walk(_tree(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, None
        elif isinstance(node, ast.ImportFrom):
            source = _source_of(module, path, node)
            for alias in node.names:
                yield node.lineno, source, alias.name


def _top_level(tree):
    blocks = [tree.body]
    while blocks:
        for node in blocks.pop():
            yield node
            if isinstance(node, (ast.If, ast.Try, ast.With)):
                blocks += [node.body, getattr(node, "orelse", []), getattr(node, "finalbody", [])]
                blocks += [handler.body for handler in getattr(node, "handlers", [])]


def _target(source, name):
    target = source + "." + name if name and source + "." + name in MODULES else source
    while target and target not in MODULES and "." in target:
        target = target.rsplit(".", 1)[0]
    return target


def _graph():
    edges = {}
    for module, path in MODULES.items():
        out = edges.setdefault(module, set())
        for _, source, name in _imports(module, path):
            target = _target(source, name)
            if target in MODULES and target != module:
                out.add(target)
    return edges


def _cycle(edges):
    """One circle of imports as a list of modules (first == last), or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(edges[node]):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(edges):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_graph_sees_imports_at_every_level():
    edges = _graph()
    assert "vnhost.procedure.recovery" in edges["vnhost.cli.common"]     # imported inside open_device
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_circle_of_imports():
    cycle = _cycle(_graph())
    assert cycle is None, "a circle of imports: " + " -> ".join(cycle)


def _defined(path):
    """The names a module defines at its top level (assignments, functions, classes; inside an
    ``if`` or ``try`` at the top level too, not inside a function or class)."""
    names, blocks = set(), [_tree(path).body]
    while blocks:
        for node in blocks.pop():
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                for target in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                    names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
            elif isinstance(node, (ast.If, ast.Try, ast.With)):
                blocks += [node.body, getattr(node, "orelse", []), getattr(node, "finalbody", [])]
                blocks += [handler.body for handler in getattr(node, "handlers", [])]
    return names


def _facade(path):
    return path.endswith("__init__.py") and "__all__" in _defined(path)


def _readme_code():
    """The README's Python examples, as one module's source."""
    with open(os.path.join(ROOT, "README.md")) as f:
        parts = f.read().split("```python\n")[1:]
    return "\n".join(part.split("```")[0] for part in parts)


def test_every_name_is_imported_from_the_module_that_defines_it():
    """No compatibility re-export: ``from vnhost.X import name`` finds ``name`` defined in X (or X's
    submodule ``name``), wherever it is written: the package, the tests, the benchmarks, the scripts,
    the README's examples."""
    defined = {module: _defined(path) for module, path in MODULES.items()}
    wrong = []
    readme = ast.parse(_readme_code())
    assert any(isinstance(node, ast.ImportFrom) for node in ast.walk(readme))
    for path in list(_sources("vnhost", "tests", "bench", "scripts")) + ["README.md"]:
        module = _name(path) if path.startswith(PACKAGE + os.sep) else "tests.x"
        found = _imports(module, path) if path != "README.md" else (
            (node.lineno, node.module, alias.name) for node in ast.walk(readme)
            if isinstance(node, ast.ImportFrom) for alias in node.names)
        for line, source, name in found:
            if name is None or source not in MODULES or name == "*":
                continue
            if name in defined[source] or source + "." + name in MODULES or _facade(MODULES[source]):
                continue
            wrong.append("{}:{}: {} from {}".format(os.path.relpath(path, ROOT), line, name, source))
    assert not wrong, "imported from a module that only imports it:\n" + "\n".join(wrong)


def test_no_module_but_a_package_facade_lists_what_it_imports_in_its_all():
    listed = {}
    for module, path in MODULES.items():
        for node in _tree(path).body:
            if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
                listed[module] = [ast.literal_eval(e) for e in node.value.elts]
    wrong = {m: sorted(set(names) - _defined(MODULES[m])) for m, names in listed.items()
             if not _facade(MODULES[m]) and set(names) - _defined(MODULES[m])}
    assert not wrong, wrong


@pytest.mark.parametrize("harness", ["calibrate_once", "calibrate_independent", "simulate"])
def test_no_monte_carlo_or_recording_harness_under_vnhost(harness):
    """Monte Carlo runs and raw-sample recordings for tests and benchmarks are not shipped to every
    Pi: they are ``tests/montecarlo.py`` and ``tests/recording.py``."""
    assert not [m for m in MODULES if m.rsplit(".", 1)[-1] in ("montecarlo", "recording")]
    assert not [m for m, path in MODULES.items() if harness in _defined(path)], harness
    assert os.path.exists(os.path.join(ROOT, "tests", "montecarlo.py"))


def test_what_every_command_opens_a_device_with_stays_light():
    """The client, the journal and the recovery that runs before every command's work import no
    numpy until there is something to put back (a light command such as ``info`` stays light)."""
    code = ("import sys\nimport vnhost.cli.common, vnhost.device, vnhost.procedure.recovery\n"
            "assert 'numpy' not in sys.modules")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


#: Imported only when asked for: numpy (``vnhost --help`` and every light command go without it) and
#: the optional extras.
HEAVY_ROOTS = ("numpy", "matplotlib", "pygeomag")


def _heavy_modules():
    """The modules that import numpy when imported (through their imports outside functions)."""
    heavy, edges = set(), {}
    for module, path in MODULES.items():
        edges[module] = set()
        for _, source, name in _imports(module, path, top_only=True):
            if source and source.split(".")[0] in HEAVY_ROOTS:
                heavy.add(module)
            target = _target(source or "", name)
            if target in MODULES and target != module:
                edges[module].add(target)
    changed = True
    while changed:
        changed = False
        for module, targets in edges.items():
            if module not in heavy and targets & heavy:
                heavy.add(module)
                changed = True
    return heavy


def test_a_function_level_import_defers_numpy_or_an_extra():
    """An import inside a function keeps a light module light: it is in a module that does not
    import numpy, and what it imports does (or is an optional extra). Everything else is imported at
    the top of its module."""
    heavy = _heavy_modules()
    assert "vnhost.cli" not in heavy and "vnhost.procedure.recovery" not in heavy and "vnhost.solver.fit" in heavy
    wrong = []
    for module, path in MODULES.items():
        top = {id(node) for node in _top_level(_tree(path))}
        for node in ast.walk(_tree(path)):
            if not isinstance(node, (ast.Import, ast.ImportFrom)) or id(node) in top:
                continue
            for alias in node.names:
                source = alias.name if isinstance(node, ast.Import) else _source_of(module, path, node)
                target = _target(source or "", None if isinstance(node, ast.Import) else alias.name)
                extra = (source or "").split(".")[0] in HEAVY_ROOTS
                if module in heavy and not extra or not extra and target not in heavy:
                    wrong.append("{}:{}: {}".format(os.path.relpath(path, ROOT), node.lineno, ast.unparse(node)))
    assert not wrong, "function-level imports that defer nothing:\n" + "\n".join(wrong)


def test_the_transport_is_the_only_importer_of_pyserial():
    """``vnhost/port.py`` owns the port; the ``vnsim://`` handler, a pyserial backend, is the one other."""
    importers = sorted({module for module, path in MODULES.items() for _, source, _ in _imports(module, path)
                        if source and source.split(".")[0] == "serial"})
    assert importers == ["vnhost.port", "vnhost.urlhandler.protocol_vnsim"], importers
