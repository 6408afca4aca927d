"""The package layout: ``lsdem`` never imports ``reference``, and ``lsdem reference`` still works.

``reference`` builds on lsdem (its decks start from lsdem's packing and schedule), so the
dependency goes one way only: lsdem reaches ``lsdem reference ...`` through the entry point
``reference`` of the group ``lsdem.commands`` (pyproject.toml), never by importing it. The
set-up that ``lsdem run --dry-run`` estimates from is lsdem.setup, not the run loop.
"""

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def imports(path):
    """(line, module) of each absolute import in ``path``, and (line, ".name") of each relative one;
    also importlib.import_module("...") and __import__("...") with a literal name."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            yield node.lineno, "." * node.level + (node.module or "")
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
            if name in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                yield node.lineno, node.args[0].value


def test_lsdem_never_imports_reference():
    found = [f"{path.relative_to(REPO)}:{line}: {module}"
             for path in sorted((REPO / "lsdem").rglob("*.py"))
             for line, module in imports(path) if module == "reference" or module.startswith("reference.")]
    assert not found, "lsdem imports reference (reference imports lsdem: a cycle):\n" + "\n".join(found)


def test_the_estimate_imports_the_set_up_not_the_run_loop():
    found = [module for _, module in imports(REPO / "lsdem" / "estimate.py") if module in (".run", "lsdem.run")]
    assert not found


def test_lsdem_reference_reaches_the_reference_cli():
    def lsdem(*args):
        return subprocess.run([sys.executable, "-m", "lsdem.cli", *args], capture_output=True, text=True,
                              timeout=300, cwd=REPO)

    shown = lsdem("reference", "--help")
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout.startswith("usage: lsdem reference [-h] {deck,run,parse,compare} ..."), shown.stdout
    assert "LIGGGHTS" in shown.stdout
    listed = lsdem("--help")
    assert listed.returncode == 0 and "reference" in listed.stdout, listed.stdout + listed.stderr
    refused = lsdem("reference", "deck", "x.toml", "--engine", "abaqus", "--out", "d")
    assert refused.returncode == 2
    assert refused.stderr.startswith("lsdem reference deck: error: argument --engine: invalid choice"), refused.stderr


def test_reference_imports_the_set_up_not_the_run_loop():
    found = [f"{path.relative_to(REPO)}:{line}: {module}"
             for path in sorted((REPO / "reference").rglob("*.py"))
             for line, module in imports(path) if module == "lsdem.run"
             or (module == "lsdem" and "import run" in path.read_text().splitlines()[line - 1])]
    assert not found, "\n".join(found)


KERNEL_IMPORTS = {"numpy", "numba", "numba.experimental", "collections", "hashlib", "os", "pathlib", "math"}


def test_kernels_import_only_numpy_numba_and_the_standard_library():
    found = [f"{path.name}:{line}: {module}" for path in sorted((REPO / "lsdem" / "kernels").glob("*.py"))
             for line, module in imports(path)
             if not module.startswith(".") and module.split(".")[0] not in {m.split(".")[0] for m in KERNEL_IMPORTS}]
    assert not found, "\n".join(found)


def test_no_kernel_takes_more_than_twelve_parameters():
    wide = []
    for path in sorted((REPO / "lsdem" / "kernels").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                count = len(node.args.args) + len(node.args.kwonlyargs)
                if count > 12:
                    wide.append(f"{path.name}: {node.name} takes {count}")
    assert not wide, "\n".join(wide)


def test_the_architecture_names_modules_that_exist():
    """docs/ARCHITECTURE.md is the layout of record: every module path it names exists."""
    import re

    text = (REPO / "docs" / "ARCHITECTURE.md").read_text()
    named = set(re.findall(r"`((?:lsdem|shtools|reference|tests)/[\w/]+\.py)`", text))
    named |= {f"lsdem/kernels/{m}.py" for m in re.findall(r"^- `(\w+)`", text.split("**lsdem.kernels**")[1]
                                                          .split("**reference**")[0], re.M)}
    assert len(named) > 10
    missing = sorted(p for p in named if not (REPO / p).exists() and "<law>" not in p)
    assert not missing, missing


def test_no_kernel_returns_a_flat_tuple_of_more_than_four():
    """Results travel in small groups (force, spring, sliding), not as long flat tuples whose
    order a caller must remember. The longer ones left are one value each (a 3x3 matrix, a grid
    cell's corner indices and weights, a Catmull-Rom stencil) or, in step._found, the thread's
    five scratch views of a contact search handed whole to forces.respond."""
    allowed = {("quaternion.py", "matrix"), ("levelset.py", "_cell"), ("levelset.py", "_catmull_rom"),
               ("step.py", "_found")}
    long = []
    for path in sorted((REPO / "lsdem" / "kernels").glob("*.py")):
        for function in ast.walk(ast.parse(path.read_text())):
            if not isinstance(function, ast.FunctionDef) or (path.name, function.name) in allowed:
                continue
            for node in ast.walk(function):
                if isinstance(node, ast.Return) and isinstance(node.value, ast.Tuple) and len(node.value.elts) > 4:
                    long.append(f"{path.name}: {function.name} returns {len(node.value.elts)}")
    assert not long, "\n".join(sorted(set(long)))
