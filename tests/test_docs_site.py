"""The docs site (mkdocs.yml, docs/): it builds with ``mkdocs build --strict`` (warnings are
errors: broken links, missing images, docstrings mkdocstrings cannot parse), every page under
docs/ is in the nav, and the docstrings' parameter names are the functions' own.

Needs the ``docs`` extra (``pip install -e ".[test,docs]"``, as CI installs); skipped without mkdocs.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def _nav_pages(nav) -> list[str]:
    """The page paths of a mkdocs ``nav`` (nested lists of ``{title: path or list}`` or bare paths)."""
    out = []
    for entry in nav:
        items = entry.values() if isinstance(entry, dict) else [entry]
        for item in items:
            if isinstance(item, list):
                out += _nav_pages(item)
            elif isinstance(item, str) and not item.startswith(("http://", "https://")):
                out.append(item)
    return out


def _config() -> dict:
    yaml = pytest.importorskip("yaml")  # a dependency of mkdocs
    with open(ROOT / "mkdocs.yml", encoding="utf-8") as f:
        return yaml.safe_load(f)


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"mkdocs build --strict failed (rc {proc.returncode}):\n{log[-6000:]}"
    assert (tmp_path / "site" / "index.html").is_file()
    assert (tmp_path / "site" / "api" / "learner" / "index.html").is_file()


def test_every_docs_page_is_in_the_nav():
    pytest.importorskip("mkdocs")
    cfg = _config()
    nav = set(_nav_pages(cfg["nav"]))
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md") if "_ext" not in p.relative_to(DOCS).parts}
    orphans = sorted(pages - nav)
    assert not orphans, f"docs pages not in mkdocs.yml's nav (add them, or they are unreachable on the site): {orphans}"
    missing = sorted(nav - pages)
    assert not missing, f"mkdocs.yml's nav names pages that do not exist: {missing}"


def test_docstring_parameter_names_are_in_the_signatures():
    """mkdocs.yml turns off griffe's ``warn_unknown_params`` because the code documents several
    parameters in one entry (``phi1, phi2: ...``); this test does that check instead: every name
    in a Google-style ``Args:`` entry is a parameter of the function (or of the class's
    ``__init__``), unless the function takes ``**kwargs``."""
    pytest.importorskip("mkdocs")
    griffe = pytest.importorskip("griffe")
    # the search paths of mkdocs.yml: qirl_envs (folder envs/) through the symlink docs/_ext/src/qirl_envs
    search = [str(DOCS / "_ext" / "src"), str(ROOT), *sys.path]
    loader = griffe.GriffeLoader(docstring_parser=griffe.Parser.google, search_paths=search, allow_inspection=False)
    packages = [loader.load(name) for name in ("qirl_torch", "qirl_envs")]
    bad, checked = [], 0

    def params_of(obj):
        if obj.is_class:
            init = obj.members.get("__init__")
            return init.parameters if init is not None and init.is_function else None
        return obj.parameters

    def walk(obj):
        nonlocal checked
        for member in obj.members.values():
            if member.is_alias:
                continue
            if member.is_module or member.is_class:
                walk(member)
            if not (member.is_function or member.is_class) or member.docstring is None:
                continue
            params = params_of(member)
            if params is None:
                continue
            names = {p.name for p in params}
            if any(p.kind is griffe.ParameterKind.var_keyword for p in params):
                continue
            sections = member.docstring.parse(
                griffe.Parser.google, warn_unknown_params=False, warn_missing_types=False, warnings=False
            )
            for section in sections:
                if section.kind is not griffe.DocstringSectionKind.parameters:
                    continue
                for item in section.value:
                    for name in item.name.split(","):
                        name = name.strip().lstrip("*")
                        checked += 1
                        if name and name not in names:
                            bad.append(f"{member.path}: documents {name!r}, signature has {sorted(names)}")

    for package in packages:
        walk(package)
    assert checked > 100, f"only {checked} documented parameters found: is the Google parser finding Args sections?"
    assert not bad, "docstring parameters that are not in the signature:\n" + "\n".join(bad)
