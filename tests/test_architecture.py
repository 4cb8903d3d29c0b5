"""The repository's structure, checked statically: no import circle among the project's modules,
no function on the Blender side (``rig/``, ``rendering/``) that could live in the numpy core, no
function longer than ``MAX_FUNCTION_LINES``, no import inside a function on the Blender side
without a ``# deferred: <reason>`` comment, no reference to files outside the repository or to
tracker numbers, and a developer guide that names every top-level folder and every build
command. Each check runs once on a small made-up case it
must reject, so a check that can no longer fail is noticed."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["nimble_addon", "rig", "rendering", "operators", "panels"]
SKIP_DIRS = {".git", ".venv", "output", "__pycache__", "node_modules"}


def project_files(suffixes=(".py",)):
    for path in sorted(ROOT.rglob("*")):
        rel = path.relative_to(ROOT)
        if any(part in SKIP_DIRS for part in rel.parts) or not path.is_file():
            continue
        if path.suffix in suffixes:
            yield path


# --------------------------------------------------------------------------- import graph
def module_name(path):
    """'rig.hand' for rig/hand.py, 'rig' for rig/__init__.py, '' for the root __init__.py."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imported_modules(tree, name, is_package, known):
    """Project modules imported anywhere in ``tree`` (module level and inside functions) by the
    module ``name``. ``from . import x`` names the submodule x when it exists."""
    package = name if is_package else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".") if package else []
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                base = ".".join(base + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            targets = [f"{base}.{a.name}".lstrip(".") if f"{base}.{a.name}".lstrip(".") in known
                       else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def import_graph(sources):
    """sources: {module name: (source text, is_package)} -> {module: set of imported modules}."""
    known = set(sources)
    return {name: imported_modules(ast.parse(src), name, pkg, known)
            for name, (src, pkg) in sources.items()}


def find_cycle(graph):
    """One import circle as a list of modules (first == last), or None."""
    state = {}

    def visit(node, stack):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt, stack)
                if found:
                    return found
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node, [])
            if found:
                return found
    return None


def project_sources():
    files = [ROOT / "__init__.py"] + [f for p in PACKAGES for f in sorted((ROOT / p).rglob("*.py"))]
    return {module_name(f): (f.read_text(), f.name == "__init__.py") for f in files}


def test_import_circle_check_can_fail():
    made_up = {
        "pkg": ("", True),
        "pkg.a": ("from . import b\n", False),
        "pkg.b": ("def f():\n    from .c import g\n", False),
        "pkg.c": ("from .a import x\n", False),
    }
    cycle = find_cycle(import_graph(made_up))
    assert cycle is not None and set(cycle) == {"pkg.a", "pkg.b", "pkg.c"}
    made_up["pkg.c"] = ("import numpy\n", False)
    assert find_cycle(import_graph(made_up)) is None


#: Each layer may import only itself and the layers listed after it.
LAYERS = [("operators", "panels"), ("rendering",), ("rig",), ("nimble_addon",)]


def layer_violations(graph):
    """['a -> b'] for imports that go up the layers (``LAYERS``)."""
    rank = {pkg: i for i, names in enumerate(LAYERS) for pkg in names}
    out = []
    for mod, targets in graph.items():
        here = rank.get(mod.split(".")[0])
        for t in sorted(targets):
            there = rank.get(t.split(".")[0])
            if here is not None and there is not None and there < here:
                out.append(f"{mod} -> {t}")
    return out


def test_layer_check_can_fail():
    graph = {"rig.a": {"rendering.b", "nimble_addon.c"}, "nimble_addon.c": {"rig.a"},
             "panels.p": {"rig.a", "operators.o"}}
    assert layer_violations(graph) == ["rig.a -> rendering.b", "nimble_addon.c -> rig.a"]


def test_imports_follow_the_layers():
    violations = layer_violations(import_graph(project_sources()))
    assert not violations, "imports against the layer order (docs/DEVELOPING.md):\n" + \
        "\n".join(violations)


def test_no_import_circle():
    graph = import_graph(project_sources())
    assert len(graph) > 40 and sum(map(len, graph.values())) > 60
    cycle = find_cycle(graph)
    assert cycle is None, "import circle: " + " -> ".join(cycle)


# --------------------------------------------------------------------------- the Blender side
#: Names of Blender's modules; a function naming one of them (or a name imported from them)
#: uses Blender.
BLENDER_MODULES = {"bpy", "bpy_extras", "mathutils", "bmesh", "gpu", "_bpy", "addon_utils"}


def blender_attributes():
    """Attribute names that only Blender data has: every RNA property and function name of
    ``bpy.types`` and the methods of Blender's collections and structs (``foreach_get``, ...)
    that numpy arrays, the builtins and ``pathlib.Path`` do not also have, plus the
    properties the project registers on Blender types (``bpy.types.Object.nimble = ...``), less
    the attributes of the core's own classes (``core_attributes``)."""
    bpy = pytest.importorskip("bpy")
    import numpy as np

    names = set(dir(bpy.types.bpy_prop_collection)) | set(dir(bpy.types.bpy_struct))
    for type_name in dir(bpy.types):
        rna = getattr(getattr(bpy.types, type_name), "bl_rna", None)
        if rna is not None:
            names |= {p.identifier for p in rna.properties} | {f.identifier for f in rna.functions}
    for other in (np, np.ndarray, np.random.Generator, dict, list, tuple, set, str, bytes, int,
                  float, object, type, Path):
        names -= set(dir(other))
    names -= core_attributes()
    registered = re.compile(r"bpy\.types\.\w+\.(\w+)\s*=")
    for path in project_files():
        names |= set(registered.findall(path.read_text()))
    return names


def core_attributes():
    """Attribute names the core's own classes define (fields, class attributes, methods,
    ``self.x = ...``): such an attribute may be a core object's, not Blender data."""
    out = set()
    for path in sorted((ROOT / "nimble_addon").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                        out.add(item.name)
                    elif isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                        out.add(item.target.id)
                    elif isinstance(item, ast.Assign):
                        out.update(t.id for t in item.targets if isinstance(t, ast.Name))
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) \
                    and isinstance(node.value, ast.Name) and node.value.id == "self":
                out.add(node.attr)
    return out


def blender_functions(tree, imported_users, attributes):
    """Names of the top-level functions and methods in ``tree`` that use Blender: they name a
    Blender module or a name imported from one, read or call an attribute in ``attributes``
    (Blender data), or call (directly or through other functions of the module) a function that
    does, including the project's Blender-side functions named in ``imported_users``. Returns
    (all functions {qualified name: node}, set of users)."""
    blender_names = set(BLENDER_MODULES)
    for node in ast.walk(tree):
        top = (node.module or "").split(".")[0] if isinstance(node, ast.ImportFrom) else None
        if top in BLENDER_MODULES:
            blender_names.update(a.asname or a.name for a in node.names)
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in BLENDER_MODULES:
                    blender_names.add((a.asname or a.name).split(".")[0])
    blender_names |= set(imported_users)
    functions = {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            functions[node.name] = node
        elif isinstance(node, ast.ClassDef):
            bases = {ast.unparse(b).split(".")[0] for b in node.bases}
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    # a method of a class deriving from a Blender type uses Blender
                    functions[f"{node.name}.{item.name}"] = item
                    if bases & blender_names:
                        blender_names.add(f"{node.name}.{item.name}")
    # what a function calls or reads: plain names, and attributes of ``self``, ``cls`` or an
    # imported name (``pose_mod.apply_theta``); not methods of arbitrary objects
    imported_names = {"self", "cls"}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            imported_names.update((a.asname or a.name).split(".")[0] for a in node.names)
    names_in = {q: {n.id for n in ast.walk(f) if isinstance(n, ast.Name)}
                | {n.attr for n in ast.walk(f) if isinstance(n, ast.Attribute)
                   and isinstance(n.value, ast.Name) and n.value.id in imported_names}
                for q, f in functions.items()}
    attrs_in = {q: {n.attr for n in ast.walk(f) if isinstance(n, ast.Attribute)}
                for q, f in functions.items()}
    users = {q for q in functions if q in blender_names or names_in[q] & blender_names
             or attrs_in[q] & attributes}
    changed = True
    while changed:
        changed = False
        for q in functions:
            short = q.rpartition(".")[2]
            if q not in users and names_in[q] & ({u.rpartition(".")[2] for u in users} - {short}):
                users.add(q)
                changed = True
    return functions, users


def bpy_free_functions(sources, attributes):
    """sources: {relative path: text} of Blender-side modules -> ['path: name', ...] of the
    top-level functions, and of the classes none of whose methods, that neither name Blender,
    touch Blender data (``attributes``) nor call a function that does."""
    trees = {p: ast.parse(src) for p, src in sources.items()}
    users_by_module = {p: set() for p in trees}
    # functions of other Blender-side modules, by name, that use Blender (iterated to a fixpoint)
    for _ in range(5):
        imported = {q.rpartition(".")[2] for us in users_by_module.values() for q in us}
        for p, tree in trees.items():
            users_by_module[p] = blender_functions(tree, imported, attributes)[1]
    out = []
    for p, tree in trees.items():
        functions, _ = blender_functions(tree, set(), attributes)
        units = {}
        for q in functions:
            units.setdefault(q.partition(".")[0] if "." in q else q, []).append(q)
        out += [f"{p}: {unit}" for unit, members in units.items()
                if not any(m in users_by_module[p] for m in members)]
    return out


def test_bpy_free_check_can_fail():
    made_up = {
        "side/a.py": "import bpy\n\ndef uses():\n    return bpy.data\n\n"
                     "def through():\n    return uses()\n\ndef pure(x):\n    return x + 1\n\n"
                     "def data_api(obj):\n    return obj.vertex_groups\n\n"
                     "class Mixed:\n    def pure(self):\n        return 1\n\n"
                     "    def blender(self):\n        return bpy.context\n\n"
                     "class Pure:\n    def f(self):\n        return 1\n",
        "side/b.py": "from .a import through\n\ndef via_other_module():\n    return through()\n\n"
                     "def pure_too():\n    return 2\n",
    }
    free = bpy_free_functions(made_up, {"vertex_groups"})
    assert sorted(free) == ["side/a.py: Pure", "side/a.py: pure", "side/b.py: pure_too"]


def test_blender_side_has_no_bpy_free_function():
    sources = {str(f.relative_to(ROOT)): f.read_text()
               for d in ("rig", "rendering") for f in sorted((ROOT / d).glob("*.py"))}
    assert len(sources) > 10
    free = bpy_free_functions(sources, blender_attributes())
    assert not free, ("functions on the Blender side that use neither bpy nor mathutils "
                      "(they belong in nimble_addon/):\n" + "\n".join(free))


# --------------------------------------------------------------------------- function size
MAX_FUNCTION_LINES = 100
#: Functions allowed over the limit (module.qualified name): this one is being split in another
#: branch; the list is emptied once that lands.
LONG_FUNCTIONS_ALLOWED = {
    "nimble_addon.build.appearance.builder.build_appearance",
}


def long_functions(sources, limit=MAX_FUNCTION_LINES):
    """sources: {module name: source text} -> {"module.Class.function": lines} of the functions
    (methods and nested functions too) longer than ``limit`` lines, from ``def`` to the last
    line of the body."""
    out = {}

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}.{child.name}"
                n = child.end_lineno - child.lineno + 1
                if n > limit:
                    out[name] = n
                visit(child, name)
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}.{child.name}")
            else:
                visit(child, prefix)

    for module, src in sources.items():
        visit(ast.parse(src), module)
    return out


def test_function_length_check_can_fail():
    def body(n, indent):
        return "".join(f"{indent}x{i} = {i}\n" for i in range(n))

    made_up = {"pkg.a": "def short():\n" + body(99, "    ") + "\n\nclass K:\n"
                        "    def long(self):\n" + body(99, "        ")
                        + "        def inner():\n            pass\n"}
    assert long_functions(made_up) == {"pkg.a.K.long": 102}
    assert long_functions(made_up, limit=102) == {}


def test_no_function_is_longer_than_the_limit():
    sources = {module_name(f): f.read_text() for f in project_files()}
    assert len(sources) > 100
    found = long_functions(sources)
    stale = LONG_FUNCTIONS_ALLOWED - set(found)
    found = {k: v for k, v in found.items() if k not in LONG_FUNCTIONS_ALLOWED}
    assert not found, (f"functions over {MAX_FUNCTION_LINES} lines (split them into named "
                       "steps):\n" + "\n".join(f"{k}: {v}" for k, v in sorted(found.items())))
    assert not stale, "allowed long functions that are short now (drop them from the list): " \
        + ", ".join(sorted(stale))


# --------------------------------------------------------------------------- imports in functions
DEFERRED = re.compile(r"#\s*deferred:\s*\S")


def undeclared_function_imports(sources):
    """sources: {path: text} -> ['path:line: import'] of the imports inside functions that carry
    no ``# deferred: <reason>`` comment on their first line or the line above."""
    out = []
    for path, src in sources.items():
        lines = src.splitlines()
        seen = set()
        for fn in ast.walk(ast.parse(src)):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)) and node.lineno not in seen:
                    seen.add(node.lineno)
                    here = lines[node.lineno - 1]
                    above = lines[node.lineno - 2] if node.lineno > 1 else ""
                    if not (DEFERRED.search(here) or DEFERRED.search(above)):
                        out.append((path, node.lineno, here.strip()))
    return [f"{p}:{n}: {text}" for p, n, text in sorted(out)]


def test_function_import_check_can_fail():
    made_up = {"side/a.py": "import bpy\n\ndef f():\n    import os\n    return os\n\n"
                            "def g():\n    import json  # deferred: only here\n\n"
                            "def h():\n    # deferred: heavy\n    from . import b\n\n"
                            "class C:\n    def m(self):\n        def inner():\n"
                            "            from .c import d  # deferred:\n"}
    assert undeclared_function_imports(made_up) == ["side/a.py:4: import os",
                                                    "side/a.py:17: from .c import d  # deferred:"]


def test_blender_side_imports_at_module_level():
    sources = {str(f.relative_to(ROOT)): f.read_text()
               for d in ("rig", "rendering", "operators", "panels")
               for f in sorted((ROOT / d).rglob("*.py"))}
    assert len(sources) > 30
    found = undeclared_function_imports(sources)
    assert not found, ("imports inside functions (move them to the top of the module, or say "
                       "why not with '# deferred: <reason>'):\n" + "\n".join(found))


def test_batch_folder_commands_run_without_bpy(tmp_path):
    """``list`` (like verify, merge and convert) imports neither bpy nor the scene code."""
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import run_cli; "
            "ext = run_cli.load_extension(); code = ext.cli_main(['list']); "
            "print('exit', code, 'bpy' in sys.modules)")
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", code, str(ROOT / "rendering")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "exit 0 False", res.stdout + res.stderr


# --------------------------------------------------------------------------- self-contained
TEXT_SUFFIXES = (".py", ".md", ".toml", ".txt", ".sh", ".json", ".cfg", ".yml", ".yaml")
OUTSIDE = re.compile(r"shared/|\bissues?\s*(#|n(o|umber)\.?\s*)?\d+", re.IGNORECASE)


def outside_references(texts):
    """texts: {name: text} -> ['name:line: text'] of lines citing the team folder or a tracker
    number."""
    return [f"{name}:{i}: {line.strip()}" for name, text in texts.items()
            for i, line in enumerate(text.splitlines(), 1) if OUTSIDE.search(line)]


def test_outside_reference_check_can_fail():
    made_up = {"a.md": "see shared/DESIGN.md\n", "b.py": '"""Done in issue 12."""\n',
               "c.py": "# Issue #3\n", "d.md": "an issue with numbers 1 2 3\n"}
    assert [r.split(":")[0] for r in outside_references(made_up)] == ["a.md", "b.py", "c.py"]


def test_no_reference_outside_the_repository():
    texts = {str(f.relative_to(ROOT)): f.read_text(errors="replace")
             for f in project_files(TEXT_SUFFIXES) if f.stat().st_size < 2_000_000}
    this = str(Path(__file__).relative_to(ROOT))
    texts.pop(this)  # its made-up cases must name what they reject
    assert len(texts) > 100
    found = outside_references(texts)
    assert not found, "references to files outside the repository or tracker numbers:\n" + \
        "\n".join(found)


# --------------------------------------------------------------------------- the guide
def top_level_folders():
    return sorted(p.name for p in ROOT.iterdir() if p.is_dir() and not p.name.startswith(".")
                  and p.name not in SKIP_DIRS)


def build_commands():
    """The model-building commands: ``python -m`` of every module of nimble_addon/build that
    runs as a program (a package's ``__main__.py`` or a ``__name__ == "__main__"`` block)."""
    out = []
    for path in sorted((ROOT / "nimble_addon" / "build").rglob("*.py")):
        if path.name == "__main__.py":
            out.append(f"python -m {module_name(path.parent)}")
        elif '__name__ == "__main__"' in path.read_text():
            out.append(f"python -m {module_name(path)}")
    return out


def benchmarks():
    return [str(p.relative_to(ROOT)) for p in sorted((ROOT / "benchmarks").glob("bench_*.py"))]


def missing_from_guide(guide, folders, commands):
    """Folders not named as a code span starting with the name and a slash; commands (or
    benchmark files) not named at all."""
    missing = [f"folder {f}/" for f in folders if f"`{f}/" not in guide]
    missing += [f"command {c}" for c in commands
                if not re.search(re.escape(c) + r"(?![\w.])", guide)]
    return missing


def test_guide_check_can_fail():
    guide = "| `docs/` | documentation |\n```\npython -m pkg.build\n```\n"
    assert missing_from_guide(guide, ["docs", "tests"], ["python -m pkg.build",
                                                          "python -m pkg.build.x"]) == \
        ["folder tests/", "command python -m pkg.build.x"]


def test_developing_guide_names_every_folder_and_build_command():
    guide = (ROOT / "docs" / "DEVELOPING.md").read_text()
    folders, commands = top_level_folders(), build_commands() + benchmarks()
    assert "nimble_addon" in folders and len(commands) >= 4
    missing = missing_from_guide(guide, folders, commands)
    assert not missing, "docs/DEVELOPING.md does not name: " + ", ".join(missing)
