"""No function in panto_ros is longer than a reader can hold: 80 lines, from the source.

A function's length is its ``ast`` extent (``end_lineno - lineno + 1``: signature,
docstring and body, nested functions included). The few still longer are named below
with their length; the list may only shrink.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'panto_ros'
MAX_LINES = 80

#: Functions still over MAX_LINES, each at most its length here. Split one and remove it
#: (a listed function at or under MAX_LINES fails, so the list shrinks); none may be added.
#: fit_lumped: the least-squares fit of a lumped chain, a candidate for its own split.
ALLOWED = {
    'panto_ros/physics/rig/pantograph_id.py::fit_lumped': 85,
    # A numba kernel: one compiled loop over the horizon's steps, whose locals stay in
    # registers; split into calls, each would pass and return the modal state (issue 22,
    # part 5, the bridge's per-sample cost).
    'panto_ros/physics/catenary/kernels.py::_modal_steps': 100,
}


def function_lengths(root: Path = PACKAGE) -> dict[str, int]:
    """Return 'path::Class.function' -> lines for every function under ``root``.

    The path is relative to ``root``'s parent (the repository for panto_ros).
    """
    out = {}
    for path in sorted(root.rglob('*.py')):
        rel = path.relative_to(root.parent).as_posix()

        def walk(node, prefix, rel=rel):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    name = prefix + child.name
                    out[f'{rel}::{name}'] = child.end_lineno - child.lineno + 1
                    walk(child, name + '.')
                elif isinstance(child, ast.ClassDef):
                    walk(child, prefix + child.name + '.')

        walk(ast.parse(path.read_text(), str(path)), '')
    return out


def test_the_length_measure_counts_what_it_should(tmp_path):
    pkg = tmp_path / 'panto_ros'
    pkg.mkdir()
    body = '\n'.join(f'        x = {i}' for i in range(3))
    (pkg / 'm.py').write_text(f'class A:\n    def f(self):\n{body}\n\n\ndef g():\n    pass\n')
    lengths = function_lengths(pkg)
    assert lengths == {'panto_ros/m.py::A.f': 4, 'panto_ros/m.py::g': 2}


def test_no_function_is_longer_than_80_lines():
    lengths = function_lengths()
    assert len(lengths) > 500   # the whole package was read
    too_long = {k: n for k, n in lengths.items() if n > MAX_LINES and k not in ALLOWED}
    assert not too_long, (
        f'functions over {MAX_LINES} lines (split them where a reader would): {too_long}')
    grown = {k: (lengths[k], n) for k, n in ALLOWED.items() if lengths.get(k, 0) > n}
    assert not grown, f'allowed functions grew past their listed length (now, listed): {grown}'


def test_the_allow_list_only_shrinks():
    lengths = function_lengths()
    done = {k: lengths.get(k) for k in ALLOWED if lengths.get(k, 0) <= MAX_LINES}
    assert not done, (f'remove these from ALLOWED (split, renamed or gone; length now): '
                      f'{done}')
