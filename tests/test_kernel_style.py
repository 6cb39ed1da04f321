"""Every ``@wp.kernel`` in kernels/ groups its parameters under ``# Model:``, ``# State in:``,
``# Control:``, ``# In:``, ``# Scratch:``, ``# State out:``, ``# Out:`` comments, in that order, and
never writes a parameter of an input group (Model, State in, Control, In).

The checker reads the source (ast for the kernels, tokenize for the comments); it is itself
tested on deliberately broken modules below.
"""

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

GROUPS = ("Model", "State in", "Control", "In", "Scratch", "State out", "Out")
INPUT_GROUPS = {"Model", "State in", "Control", "In"}
ATOMICS = {"atomic_add", "atomic_sub", "atomic_max", "atomic_min", "atomic_cas", "atomic_exch"}
GROUP_COMMENT = re.compile(r"#\s*(Model|State in|Control|In|Scratch|State out|Out):")
KERNEL_FILES = sorted((Path(__file__).resolve().parents[1] / "kernels").glob("*.py"))


def _is_kernel(node: ast.FunctionDef) -> bool:
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        if isinstance(target, ast.Attribute) and target.attr == "kernel":
            return True
    return False


def _root_name(node):
    """The variable an expression such as ``a``, ``a[i]``, ``s.field[i][j]`` starts from."""
    while isinstance(node, (ast.Subscript, ast.Attribute, ast.Starred)):
        node = node.value
    return node.id if isinstance(node, ast.Name) else None


def _written(node: ast.FunctionDef):
    """(name, line, how) for every parameter element the kernel body writes."""
    for child in ast.walk(node):
        targets = []
        if isinstance(child, ast.Assign):
            targets = child.targets
        elif isinstance(child, (ast.AugAssign, ast.AnnAssign)):
            targets = [child.target]
        elif isinstance(child, ast.Call) and child.args:
            func = child.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in ATOMICS:
                yield _root_name(child.args[0]), child.lineno, name
        while targets:
            target = targets.pop()
            if isinstance(target, (ast.Tuple, ast.List)):
                targets.extend(target.elts)
            elif isinstance(target, (ast.Subscript, ast.Attribute)):
                yield _root_name(target), target.lineno, "assignment"
            elif isinstance(child, ast.AugAssign) and isinstance(target, ast.Name):
                yield target.id, target.lineno, "augmented assignment"


def check_kernel_style(path) -> list[str]:
    """Every breach of the parameter convention in one source file, as readable lines."""
    source = Path(path).read_text()
    comments = {}  # line -> group
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            match = GROUP_COMMENT.match(token.string)
            if match:
                comments[token.start[0]] = match.group(1)
    problems = []
    for node in ast.walk(ast.parse(source)):
        if not (isinstance(node, ast.FunctionDef) and _is_kernel(node)):
            continue
        group_of = {}
        order = -1
        for arg in node.args.args:
            marks = [line for line in comments if node.lineno <= line < arg.lineno]
            if not marks:
                problems.append(f"{node.name}: parameter {arg.arg} is under no group comment")
                continue
            group = comments[max(marks)]
            if GROUPS.index(group) < order:
                problems.append(f"{node.name}: parameter {arg.arg} in '# {group}:' comes after a later group")
            order = max(order, GROUPS.index(group))
            group_of[arg.arg] = group
        for name, line, how in _written(node):
            if group_of.get(name) in INPUT_GROUPS:
                problems.append(f"{node.name}: line {line} writes {name} ({how}), an input ('# {group_of[name]}:')")
    return problems


@pytest.mark.parametrize("path", KERNEL_FILES, ids=lambda p: p.name)
def test_kernels_group_their_parameters_and_never_write_inputs(path):
    assert check_kernel_style(path) == []


def test_every_kernel_module_is_seen():
    names = {p.name for p in KERNEL_FILES}
    assert {"integrate.py", "rk4.py", "implicit.py", "xpbd.py", "strain_limit.py"} <= names
    kernels = sum(isinstance(n, ast.FunctionDef) and _is_kernel(n)
                  for p in KERNEL_FILES for n in ast.walk(ast.parse(p.read_text())))
    assert kernels >= 15


GOOD = '''
import warp as wp
from typing import Any


@wp.kernel
def step(
    # Model:
    springs: Any,
    # State in:
    x_in: wp.array(dtype=wp.vec3),
    # Control:
    inv_mass: wp.array(dtype=float),
    # In:
    dt: float,
    # Scratch: zero on entry
    work: wp.array(dtype=wp.vec3),
    # State out:
    x_out: wp.array(dtype=wp.vec3),
    # Out:
    total: wp.array(dtype=float),
):
    p = wp.tid()
    dt2 = dt
    dt2 += 1.0
    work[p] = x_in[p]
    x_out[p], total[0] = work[p] * dt2, 0.0
    wp.atomic_add(total, 0, inv_mass[p])
'''


def _check(tmp_path, source):
    path = tmp_path / "module.py"
    path.write_text(source)
    return check_kernel_style(path)


def test_the_checker_accepts_a_kernel_that_follows_the_convention(tmp_path):
    assert _check(tmp_path, GOOD) == []


@pytest.mark.parametrize(("change", "expected"), [
    (("    # Model:\n", "    # Out:\n    early: wp.array(dtype=float),\n    # Model:\n"),
     "springs in '# Model:' comes after a later group"),
    (("    # Model:\n", ""), "parameter springs is under no group comment"),
    (("    work[p] = x_in[p]", "    x_in[p] = work[p]"), "writes x_in (assignment)"),
    (("    dt2 += 1.0", "    dt += 1.0"), "writes dt (augmented assignment)"),
    (("wp.atomic_add(total, 0, inv_mass[p])", "wp.atomic_max(inv_mass, p, 0.0)"), "writes inv_mass (atomic_max)"),
    (("    x_out[p], total[0] =", "    x_out[p], springs.k[0] ="), "writes springs (assignment)"),
])
def test_the_checker_finds_each_breach(tmp_path, change, expected):
    old, new = change
    assert old in GOOD
    problems = _check(tmp_path, GOOD.replace(old, new))
    assert any(expected in problem for problem in problems), problems
