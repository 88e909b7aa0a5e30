"""The documentation cannot rot: docstrings, signatures, API page, examples.

- every public name has a numpydoc docstring whose Parameters match its
  signature, with Returns (when it returns a value) and Examples sections;
- every public callable rejects an unknown keyword argument with a
  TypeError naming it (python-control's convention);
- every public name is listed in ``docs/api.rst`` and nothing else is;
- every gallery script in ``examples/`` runs and draws figures;
- the Sphinx build passes with warnings as errors (examples not re-run).
"""

import ast
import dataclasses
import doctest
import inspect
import os
import pathlib
import re
import shutil
import subprocess
import sys
import textwrap

import pytest

import dmdctrl as dc

docscrape = pytest.importorskip("numpydoc.docscrape")

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
UNKNOWN = "not_an_argument_of_dmdctrl"

PUBLIC = [name for name in dc.__all__ if callable(getattr(dc, name))]
CLASSES = [name for name in PUBLIC if inspect.isclass(getattr(dc, name))]


def _own_methods(cls):
    """Public methods and properties defined by dmdctrl (not inherited)."""
    for name, member in inspect.getmembers(cls):
        if name.startswith("_"):
            continue
        if isinstance(member, property) or isinstance(
                inspect.getattr_static(cls, name), property):
            yield name, inspect.getattr_static(cls, name)
        elif inspect.isfunction(member) or inspect.ismethod(member):
            if getattr(member, "__module__", "").startswith("dmdctrl"):
                yield name, member


METHODS = [(cls, name) for cls in CLASSES
           for name, member in _own_methods(getattr(dc, cls))
           if not isinstance(member, property)]
PROPERTIES = [(cls, name) for cls in CLASSES
              for name, member in _own_methods(getattr(dc, cls))
              if isinstance(member, property)]

def _is_exception(obj):
    return inspect.isclass(obj) and issubclass(obj, BaseException)


# Callables that take **kwargs must be called validly to test that an unknown
# keyword is still refused: register such a call here as
# ``"name" or "Class.method": lambda **extra: <valid call>(..., **extra)``.
def _proxy_mpc_call(**extra):
    plant = dc.HeatPlant2D(grid_shape=12, length=40 * 11 / 70,
                           heater_rows=[4, 7], heater_cols=[4, 7],
                           window=((1, 11), (1, 11)))
    model = dc.proxy_model(plant, steps=400, training_pairs=300)
    return dc.proxy_mpc(plant, dc.constant_field((10, 10), 0.5), model, **extra)


def _image_mpc_iosystem_call(**extra):
    model = dc.DMDcModel(A=[[0.5]], B=[[1.0]], basis=[[1.0]])
    return dc.create_image_mpc_iosystem(model, [0.5], **extra)


VALID_CALLS = {"proxy_mpc": _proxy_mpc_call,
               "create_image_mpc_iosystem": _image_mpc_iosystem_call,
               "CaseStudyConfig.quick": lambda **extra: dc.CaseStudyConfig.quick(
                   steps=5, **extra),
               "RobustnessConfig.quick": lambda **extra: dc.RobustnessConfig.quick(
                   steps=5, **extra)}


# ------------------------------------------------------------- docstrings
def _signature_names(function, skip_self):
    names = []
    for parameter in inspect.signature(function).parameters.values():
        if parameter.name.startswith("_"):
            continue   # private (e.g. internal dataclass fields)
        if parameter.kind is parameter.VAR_POSITIONAL:
            names.append("*" + parameter.name)
        elif parameter.kind is parameter.VAR_KEYWORD:
            names.append("**" + parameter.name)
        else:
            names.append(parameter.name)
    return names[1:] if skip_self and names else names


def _documented_names(section):
    names = []
    for entry in section:
        names.extend(part.strip() for part in entry.name.split(",")
                     if part.strip())
    return names


def _returns_value(function):
    """Whether the function's source returns (or yields) a value."""
    source = textwrap.dedent(inspect.getsource(inspect.unwrap(function)))
    tree = ast.parse(source).body[0]
    for node in ast.walk(tree):
        if isinstance(node, (ast.Yield, ast.YieldFrom)):
            return True
        if isinstance(node, ast.Return) and node.value is not None and not (
                isinstance(node.value, ast.Constant) and node.value.value is None):
            return True
    return False


def _check_parameters(doc, function, where, skip_self, extra_sections=()):
    """Every argument documented (in Parameters, or in `extra_sections`)."""
    expected = _signature_names(function, skip_self)
    documented = _documented_names(doc["Parameters"])
    for section in extra_sections:
        documented += _documented_names(doc[section])
    if expected:
        assert documented, f"{where}: no Parameters section"
    missing = [name for name in expected if name not in documented]
    assert not missing, f"{where}: parameters not documented: {missing}"
    unknown = [name for name in _documented_names(doc["Parameters"])
               if name not in expected]
    assert not unknown, f"{where}: documented parameters not in the " \
                        f"signature: {unknown}"


@pytest.mark.parametrize("name", PUBLIC)
def test_public_name_has_numpydoc_docstring(name):
    obj = getattr(dc, name)
    assert inspect.getdoc(obj), f"{name} has no docstring"
    if _is_exception(obj):
        # exceptions and warnings take the message only
        doc = docscrape.ClassDoc(obj, config={"show_class_members": False})
    elif inspect.isclass(obj):
        doc = docscrape.ClassDoc(obj, config={"show_class_members": False})
        # result objects document their fields as Attributes (numpydoc style)
        extra = ("Attributes",) if dataclasses.is_dataclass(obj) else ()
        _check_parameters(doc, obj.__init__, name, skip_self=True,
                          extra_sections=extra)
    else:
        doc = docscrape.FunctionDoc(obj)
        _check_parameters(doc, obj, name, skip_self=False)
        if _returns_value(obj):
            assert doc["Returns"] or doc["Yields"], f"{name}: no Returns section"
    assert doc["Summary"], f"{name}: no one-line summary"
    assert doc["Examples"], f"{name}: no Examples section"
    assert any(line.lstrip().startswith(">>>") for line in doc["Examples"]), \
        f"{name}: the Examples section has no runnable (>>>) example"


@pytest.mark.parametrize("where", [f"{cls}.{name}" for cls, name in METHODS])
def test_public_method_docstring(where):
    cls, name = where.split(".")
    method = getattr(getattr(dc, cls), name)
    doc = docscrape.FunctionDoc(method)
    assert doc["Summary"], f"{where}: no docstring summary"
    bound = inspect.ismethod(method)   # classmethods are bound to the class
    _check_parameters(doc, method, where, skip_self=not bound)
    if _returns_value(method):
        assert doc["Returns"] or doc["Yields"], f"{where}: no Returns section"


def _method_examples():
    """The public methods whose docstrings hold a runnable example.

    ``--doctest-modules`` collects the package's functions and classes,
    but skips the methods of classes re-exported from private modules
    (their globals are not the collecting module's), so they run here.
    """
    found = []
    for cls, name in METHODS:
        method = inspect.unwrap(getattr(getattr(dc, cls), name))
        if ">>>" in (inspect.getdoc(method) or ""):
            found.append(f"{cls}.{name}")
    return found


@pytest.mark.parametrize("where", _method_examples())
def test_public_method_example_runs(where):
    cls, name = where.split(".")
    method = inspect.unwrap(getattr(getattr(dc, cls), name))
    test = doctest.DocTestFinder(recurse=False).find(
        method, where, globs={}, module=False)[0]
    runner = doctest.DocTestRunner(
        optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS)
    report = []
    result = runner.run(test, out=report.append)
    assert result.failed == 0, "".join(report)


@pytest.mark.parametrize("where", [f"{cls}.{name}"
                                   for cls, name in PROPERTIES])
def test_public_property_docstring(where):
    cls, name = where.split(".")
    prop = inspect.getattr_static(getattr(dc, cls), name)
    assert inspect.getdoc(prop), f"{cls}.{name}: property without docstring"


# ------------------------------------------------------ unknown keywords
def _call_with_unknown_keyword(key, function):
    if key in VALID_CALLS:
        return VALID_CALLS[key](**{UNKNOWN: 1})
    return function(**{UNKNOWN: 1})


@pytest.mark.parametrize("key", PUBLIC + [f"{cls}.{name}" for cls, name in METHODS])
def test_unknown_keyword_is_a_type_error(key):
    owner, _, attribute = key.partition(".")
    function = getattr(dc, owner)
    if attribute:
        function = getattr(function, attribute)
    if _is_exception(function):
        # built-in exception constructors refuse keywords without naming them
        with pytest.raises(TypeError):
            function(**{UNKNOWN: 1})
        return
    takes_any = any(p.kind is p.VAR_KEYWORD for p in inspect.signature(
        function, follow_wrapped=False).parameters.values())
    if takes_any and key not in VALID_CALLS:
        pytest.fail(f"{key} takes **kwargs: register a valid call in "
                    "tests/test_docs.py VALID_CALLS so that its rejection of "
                    "unknown keywords is tested")
    with pytest.raises(TypeError, match=UNKNOWN):
        _call_with_unknown_keyword(key, function)


# ---------------------------------------------------------------- api.rst
def _api_names():
    text = (ROOT / "docs" / "api.rst").read_text()
    names = set(re.findall(r"^\.\. (?:py:data|py:function|py:class|autoclass|"
                           r"autofunction|autodata)::\s*(?:dmdctrl\.)?(\w+)",
                           text, flags=re.MULTILINE))
    for block in re.findall(r"^\.\. autosummary::\n((?:[ \t]+.*\n|\n)+)", text,
                            flags=re.MULTILINE):
        for line in block.splitlines():
            line = line.strip()
            if line and not line.startswith(":"):
                names.add(line.removeprefix("dmdctrl."))
    return names


def test_api_page_lists_every_public_name_and_nothing_else():
    listed = _api_names()
    missing = sorted(set(dc.__all__) - listed)
    assert not missing, f"add to docs/api.rst: {missing}"
    stale = sorted(listed - set(dc.__all__))
    assert not stale, f"docs/api.rst lists names not in dmdctrl.__all__: {stale}"


def test_all_is_consistent():
    assert len(set(dc.__all__)) == len(dc.__all__), "duplicates in __all__"
    for name in dc.__all__:
        assert hasattr(dc, name), f"dmdctrl.__all__ names a missing {name}"


# ------------------------------------------------------------- examples
# Runs an example as sphinx-gallery does (a fresh __main__, Agg backend) and
# reports how many figures it left in its namespace, i.e. what the gallery's
# scraper will show.
_RUNNER = """
import runpy, sys
from matplotlib.figure import Figure
namespace = runpy.run_path(sys.argv[1], run_name="__main__")
count = 0
for value in namespace.values():
    for item in value if isinstance(value, (tuple, list)) else (value,):
        count += isinstance(item, Figure)
print("FIGURES", count)
"""


def test_examples_exist():
    assert any(path.name.startswith("plot_") for path in EXAMPLES)


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_has_gallery_header(path):
    docstring = ast.get_docstring(ast.parse(path.read_text()))
    assert docstring, f"{path.name}: no module docstring (the gallery title)"
    lines = docstring.splitlines()
    assert len(lines) >= 2 and set(lines[1]) == {"="} and \
        len(lines[1]) >= len(lines[0]), f"{path.name}: docstring must start " \
                                       "with a title underlined by '='"


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(path, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [
                   p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
                   if p]))
    # one BLAS thread per example: under pytest-xdist the workers already
    # use the cores, and oversubscribed BLAS threads slow small SVDs 20-fold
    for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(variable, "1")
    completed = subprocess.run([sys.executable, "-c", _RUNNER, str(path)],
                               cwd=tmp_path, env=env, capture_output=True,
                               text=True, timeout=300)
    assert completed.returncode == 0, completed.stderr[-3000:]
    figures = int(re.search(r"FIGURES (\d+)", completed.stdout).group(1))
    assert figures >= 1, f"{path.name} draws no figure"
    assert not list(tmp_path.iterdir()), f"{path.name} writes files"


# ------------------------------------------------------------ Sphinx build
def test_sphinx_build_has_no_warnings(tmp_path):
    """Build the HTML docs with -W (gallery scripts are run above instead)."""
    pytest.importorskip("sphinx")
    pytest.importorskip("sphinx_gallery")
    pytest.importorskip("pydata_sphinx_theme")
    # Build a copy: autosummary and sphinx-gallery write into the source tree.
    shutil.copytree(ROOT / "docs", tmp_path / "docs", ignore=shutil.ignore_patterns(
        "_build", "generated", "auto_examples", "sg_execution_times.rst"))
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    completed = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
         "html", "-D", "plot_gallery=0", str(tmp_path / "docs"),
         str(tmp_path / "html")], env=env, capture_output=True, text=True,
        timeout=300)
    assert completed.returncode == 0, completed.stderr[-5000:]
    assert (tmp_path / "html" / "api.html").exists()
    for name in PUBLIC:
        assert (tmp_path / "html" / "generated" / f"dmdctrl.{name}.html").exists()
    # class pages document their public methods and properties
    for cls, name in METHODS + PROPERTIES:
        page = (tmp_path / "html" / "generated" / f"dmdctrl.{cls}.html").read_text()
        assert f'id="dmdctrl.{cls}.{name}"' in page, f"{cls}.{name} not documented"


def _python_blocks(rst_path):
    """The ``.. code-block:: python`` blocks of an rst page, dedented."""
    blocks, lines = [], rst_path.read_text().splitlines()
    for index, line in enumerate(lines):
        if line.strip() == ".. code-block:: python":
            body = []
            for following in lines[index + 1:]:
                if following.strip() and not following.startswith("   "):
                    break
                body.append(following)
            blocks.append(textwrap.dedent("\n".join(body)))
    return blocks


def _run_script(code, tmp_path, name):
    script = tmp_path / name
    script.write_text(code)
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))
    for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(variable, "1")
    return subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)


def test_quickstart_code_runs(tmp_path):
    """The quick-start page's code, run top to bottom, works as written."""
    blocks = _python_blocks(ROOT / "docs" / "quickstart.rst")
    assert len(blocks) >= 5
    completed = _run_script("\n\n".join(blocks), tmp_path, "quickstart.py")
    assert completed.returncode == 0, completed.stderr[-3000:]


def test_readme_usage_example_runs(tmp_path):
    """The README's python-control example works as written and its comments hold."""
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)
    assert len(blocks) == 1
    completed = _run_script(blocks[0], tmp_path, "readme.py")
    assert completed.returncode == 0, completed.stderr[-3000:]
    radius, errors = completed.stdout.splitlines()[:2]
    final, limit = errors.split()
    assert abs(float(radius) - 0.931) < 1e-3
    assert abs(float(final) - 1.607) < 1e-3 and abs(float(limit) - 1.609) < 1e-3


# ---------------------------------------------------------- architecture.rst
def test_architecture_page_names_every_module():
    # the contributors' map must match the package: every module or
    # subpackage is named, and nothing that does not exist
    text = (ROOT / "docs" / "architecture.rst").read_text()
    package = ROOT / "dmdctrl"
    shipped = {f"dmdctrl/{path.relative_to(package).parts[0]}"
               + ("/" if path.parent != package else "")
               for path in package.rglob("*.py") if "__pycache__" not in path.parts}
    shipped.discard("dmdctrl/__init__.py")
    named = set(re.findall(r"``(dmdctrl/[\w/.]+)``", text))
    missing = sorted(shipped - named)
    assert not missing, f"docs/architecture.rst does not name {missing}"
    inner = sorted(f"{path.parent.name}/{path.name}"
                   for path in package.glob("*/*.py")
                   if path.name != "__init__.py" and f"``{path.name}``" not in text)
    assert not inner, f"docs/architecture.rst does not name the modules {inner}"
    stale = sorted(name for name in named if not (ROOT / name).exists())
    assert not stale, f"docs/architecture.rst names missing files {stale}"
