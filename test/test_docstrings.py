"""numpydoc on the public API of ``snake_glider_sim.model`` (issue #20, item 7).

Every name of the package's ``__all__`` that can be called (functions, classes) and every
public method or property of those classes (``__call__`` included) has a docstring that a
maintained numpydoc parser (docstring_parser, pinned in requirements.txt) reads with:

* a Parameters section naming each argument of the signature (for a class: its constructor's,
  in the class docstring, as Parameters or, for a dataclass, Attributes);
* a Returns (or Yields) section when the code returns a value;
* a Raises section when it raises for bad input: a ``raise`` in its body, or a call of a
  function or method of the model library that raises (followed through the library's own
  code, any depth).

Which sections are required comes from the code (signature and syntax tree), not from the
docstring; the sections themselves are read by the parser.
"""
import ast
import dataclasses
import inspect
import pkgutil
import textwrap

import pytest
from docstring_parser import DocstringStyle, ParseError, parse

import snake_glider_sim.model as model

PACKAGE = "snake_glider_sim.model"


# ------------------------------------------------------------------ what the code says
def _tree(func):
    try:
        source = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return None
    node = ast.parse(source).body[0]
    return node


def _own_nodes(node):
    """The nodes of a function's body, nested functions and classes left out."""
    stack = list(ast.iter_child_nodes(node))
    while stack:
        n = stack.pop()
        yield n
        if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            stack.extend(ast.iter_child_nodes(n))


def _called_names(node):
    for n in _own_nodes(node):
        if isinstance(n, ast.Call):
            f = n.func
            if isinstance(f, ast.Name):
                yield f.id
            elif isinstance(f, ast.Attribute):
                yield f.attr


def _library_functions():
    """name -> syntax trees of every function and method defined in the model library (one
    name may have several: the analysis follows calls by name, over-approximating)."""
    import importlib

    found = {}
    for info in pkgutil.walk_packages(model.__path__, PACKAGE + "."):
        if ".kernels" in info.name:
            continue   # compiled kernels: called with checked arguments only
        module = importlib.import_module(info.name)
        try:
            tree = ast.parse(inspect.getsource(module))
        except (OSError, TypeError):
            continue
        for n in ast.walk(tree):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                found.setdefault(n.name, []).append(n)
    return found


def raising_names(functions):
    """Names of the library's functions that raise: directly, or through a call of one that
    does (a fixed point over the call graph by name)."""
    raising = {name for name, nodes in functions.items()
               if any(isinstance(n, ast.Raise) for node in nodes for n in _own_nodes(node))}
    changed = True
    while changed:
        changed = False
        for name, nodes in functions.items():
            if name not in raising and any(c in raising for node in nodes
                                           for c in _called_names(node)):
                raising.add(name)
                changed = True
    return raising


def returns_value(node):
    for n in _own_nodes(node):
        if isinstance(n, (ast.Yield, ast.YieldFrom)):
            return True
        if isinstance(n, ast.Return) and n.value is not None and not (
                isinstance(n.value, ast.Constant) and n.value.value is None):
            return True
    return False


def may_raise(node, raising):
    if any(isinstance(n, ast.Raise) for n in _own_nodes(node)):
        return True
    return any(c in raising for c in _called_names(node))


# ------------------------------------------------------------------ what the docstring says
def _documented(doc):
    names = set()
    for p in doc.params:
        for name in p.arg_name.split(","):
            names.add(name.strip().lstrip("*"))
    return names


def _arguments(func, skip_first):
    sig = inspect.signature(func)
    names = [p.name for p in sig.parameters.values()
             if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    return names[1:] if skip_first else names


def problems(label, func, docstring, raising, *, skip_first=False, check_returns=True):
    """What the docstring of ``func`` lacks, as a list of one-line messages."""
    if not docstring or not docstring.strip():
        return [f"{label}: no docstring"]
    try:
        doc = parse(inspect.cleandoc(docstring), style=DocstringStyle.NUMPYDOC)
    except ParseError as exc:
        return [f"{label}: not numpydoc ({exc})"]
    out = []
    args = _arguments(func, skip_first)
    documented = _documented(doc)
    if args and not doc.params:
        out.append(f"{label}: no Parameters section (arguments {args})")
    else:
        missing = [a for a in args if a not in documented]
        if missing:
            out.append(f"{label}: Parameters does not name {missing}")
    node = _tree(func)
    if node is None:
        return out
    if check_returns and returns_value(node) and not (doc.many_returns or doc.returns):
        out.append(f"{label}: returns a value but has no Returns section")
    if may_raise(node, raising) and not doc.raises:
        out.append(f"{label}: raises for bad input but has no Raises section")
    return out


def _in_library(obj):
    return getattr(obj, "__module__", "").startswith(PACKAGE)


def api_problems(namespace, names, raising):
    """Every problem of the public names ``names`` of ``namespace``."""
    out = []
    for name in names:
        obj = getattr(namespace, name)
        if inspect.isfunction(obj):
            out += problems(name, obj, obj.__doc__, raising)
        elif inspect.isclass(obj):
            init = obj.__dict__.get("__init__")
            if dataclasses.is_dataclass(obj) or (init is not None and _in_library(init)):
                # The constructor's arguments are documented in the class docstring.
                out += problems(name, obj.__init__, obj.__doc__, raising, skip_first=True,
                                check_returns=False)
            elif not (obj.__doc__ or "").strip():
                out.append(f"{name}: no docstring")
            for mname in sorted(dir(obj)):
                if mname.startswith("_") and mname != "__call__":
                    continue
                raw = inspect.getattr_static(obj, mname)
                if isinstance(raw, property):
                    if _in_library(raw.fget):
                        # A property reads as an attribute: its docstring says what it is.
                        out += problems(f"{name}.{mname}", raw.fget, raw.fget.__doc__, raising,
                                        skip_first=True, check_returns=False)
                    continue
                is_static = isinstance(raw, staticmethod)
                func = raw.__func__ if isinstance(raw, (staticmethod, classmethod)) else raw
                if inspect.isfunction(func) and _in_library(func):
                    out += problems(f"{name}.{mname}", func, func.__doc__, raising,
                                    skip_first=not is_static)
    return out


@pytest.fixture(scope="module")
def raising():
    return raising_names(_library_functions())


def test_every_public_name_of_the_model_has_numpydoc_sections(raising):
    found = api_problems(model, model.__all__, raising)
    assert not found, "\n".join(found)


PROBE = '''
def complete(x, tau=None):
    """The thing.

    Parameters
    ----------
    x : float
        A length, m.
    tau : float, optional
        A torque, N m.

    Returns
    -------
    float
        Twice ``x``, m.

    Raises
    ------
    ValueError
        ``x`` is negative.
    """
    if x < 0:
        raise ValueError("x < 0")
    return 2 * x
'''


def test_the_check_sees_a_missing_section(tmp_path, monkeypatch, raising):
    """The check can fail: a docstring without each of the sections is reported, the complete
    one is not."""
    import importlib

    (tmp_path / "docstring_probe.py").write_text(PROBE)
    monkeypatch.syspath_prepend(str(tmp_path))
    func = importlib.import_module("docstring_probe").complete
    doc = func.__doc__
    sections = {name: doc.index(f"    {name}\n") for name in ("Parameters", "Returns", "Raises")}

    def without(name, until):
        return doc[:sections[name]] + (doc[sections[until]:] if until else "")

    assert problems("complete", func, doc, raising) == []
    assert problems("complete", func, None, raising) == ["complete: no docstring"]
    cases = {"no Parameters": without("Parameters", "Returns"),
             "no Returns": without("Returns", "Raises"),
             "no Raises": without("Raises", None),
             "does not name ['tau']": doc.replace("    tau : float, optional\n"
                                                  "        A torque, N m.\n", "")}
    for expected, text in cases.items():
        found = problems("complete", func, text, raising)
        assert any(expected in p for p in found), (expected, found)
