"""No module of the package over 500 lines and no function over 80: past that, a reader can no
longer hold one job in view, and a long function hides the steps it should name.

Every module under ``usn_drake/`` is parsed with ``ast`` (nothing is imported); a function's
length is ``end_lineno - lineno + 1`` (its decorators aside, its docstring included), and every
``def`` counts: methods and nested functions too. ``usn_drake/lcmtypes`` (lcm-gen's code) is
left out. Exempt are the argument parsers (one ``add_argument`` after another, which reads as a
list, not as steps) and the compiled kernels listed below.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "usn_drake"
EXCLUDED = ("lcmtypes",)
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

# argparse builders, as the package names them: cli.build_parser, each command's add_parser,
# experiments' add_experiment_parser (scene.models.make_parser makes Drake's model Parser: not one).
PARSER_NAME = re.compile(r"build_parser|add_parser|add_\w+_parser|add_arguments")
PARSER_CALLS = {"add_argument", "add_parser", "add_subparsers", "add_argument_group",
                "add_mutually_exclusive_group", "ArgumentParser"}

# numba kernels compiled with cache=True: numba stamps a file's cached kernels with the file's
# modification time and size, so any edit to the file (splitting a kernel, or moving one out)
# recompiles every kernel in it on each user's next run (minutes). wrench_space.py, all kernels,
# stays one module over the limit for the same reason.
KERNEL_FUNCTIONS = {
    ("grasping/closure_kernels.py", "link_contacts"),
    ("grasping/wrench_space.py", "_add_point"),
}
KERNEL_MODULES = {"grasping/wrench_space.py"}


def _modules() -> dict[str, ast.Module]:
    """Every module's syntax tree, by its path under ``usn_drake/`` (``app/trial_run.py``)."""
    paths = (p for p in sorted(PACKAGE.rglob("*.py"))
             if "__pycache__" not in p.parts and p.relative_to(PACKAGE).parts[0] not in EXCLUDED)
    return {p.relative_to(PACKAGE).as_posix(): ast.parse(p.read_text(), filename=str(p)) for p in paths}


def _functions(tree: ast.Module):
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node


def _length(node: ast.AST) -> int:
    return node.end_lineno - node.lineno + 1


def _is_argument_parser(node: ast.FunctionDef) -> bool:
    """Named as an argparse builder, and it declares arguments or subcommands."""
    if not PARSER_NAME.fullmatch(node.name):
        return False
    calls = (n.func for n in ast.walk(node) if isinstance(n, ast.Call))
    return any((f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", None)) in PARSER_CALLS for f in calls)


def test_no_module_is_over_500_lines():
    long = {path: len((PACKAGE / path).read_text().splitlines()) for path in _modules()}
    too_long = [f"{path}: {n} lines" for path, n in long.items()
                if n > MAX_MODULE_LINES and path not in KERNEL_MODULES]
    assert not too_long, f"modules over {MAX_MODULE_LINES} lines (split each by job):\n" + "\n".join(too_long)


def test_no_function_is_over_80_lines():
    too_long = [f"{path}:{f.lineno} {f.name}: {_length(f)} lines"
                for path, tree in _modules().items() for f in _functions(tree)
                if _length(f) > MAX_FUNCTION_LINES and not _is_argument_parser(f)
                and (path, f.name) not in KERNEL_FUNCTIONS]
    assert not too_long, (f"functions over {MAX_FUNCTION_LINES} lines (split each into named steps):\n"
                          + "\n".join(too_long))


def test_the_exemptions_name_what_is_there():
    """A kernel renamed or moved would leave its exemption behind, silently covering nothing."""
    modules = _modules()
    for path, name in KERNEL_FUNCTIONS:
        assert path in modules and name in {f.name for f in _functions(modules[path])}, (path, name)
    assert KERNEL_MODULES <= set(modules)
    parsers = [f.name for tree in modules.values() for f in _functions(tree) if _is_argument_parser(f)]
    assert "build_parser" in parsers and "add_parser" in parsers
