"""The documentation site builds strictly and is complete and self-contained.

``mkdocs build --strict`` (the configuration of ``mkdocs.yml``, its hook ``docs/hooks.py``) is
run once into a temporary directory (outside the repository, so the checkout stays clean), then
the built site is checked: every public module of ``slider_env`` and ``slider_chain_agents``
(found here with ``pkgutil.walk_packages`` on the imported packages, independently of the
hook's own walk over the source tree) has its API page, and no page links outside the site (no
external URL but the page's own published address under ``site_url``, no relative link that
climbs out of it, no link into the shared folder beside the repository such as ``../shared``);
the 404 page (served at any path, so its links are absolute under ``site_url``'s path) links only
to files of the site. The build takes ~10-20 s.
"""

from __future__ import annotations

import importlib.util
import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlsplit

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("slider_env", "slider_chain_agents")
#: Where the site is published (mkdocs.yml's site_url): its pages' canonical links point there.
SITE_URL = (re.search(r"^site_url:\s*(\S+)", (ROOT / "mkdocs.yml").read_text(), flags=re.M) or [None, ""])[1]



def _missing(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is None
    except ModuleNotFoundError:
        return True


_MISSING = [m for m in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python") if _missing(m)]
pytestmark = pytest.mark.skipif(
    bool(_MISSING), reason=f"the docs toolchain is not installed ({', '.join(_MISSING)} missing): "
                           "pip install -e '.[docs]'")

ATTR = re.compile(r"""\b(?:href|src)\s*=\s*["']([^"']*)["']""")


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                        "-f", str(ROOT / "mkdocs.yml"), "-d", str(out)],
                       cwd=str(out), env=env, capture_output=True, text=True, timeout=300)
    problems = [line for line in (r.stdout + r.stderr).splitlines() if re.search(r"WARNING|ERROR|Error", line)]
    assert r.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(problems or [r.stderr[-4000:]])
    return out


def public_modules() -> list[str]:
    out = []
    for name in PACKAGES:
        pkg = __import__(name)
        out.append(name)
        out += [m.name for m in pkgutil.walk_packages(pkg.__path__, name + ".")]
    return [m for m in out if not any(part.startswith("_") for part in m.split("."))]


def pages(site: Path) -> list[Path]:
    return sorted(site.rglob("*.html"))


def test_every_public_module_has_an_api_page(site):
    missing, empty = [], []
    for m in public_modules():
        page = site / "api" / m / "index.html"
        if not page.is_file():
            missing.append(m)
        elif f'id="{m}"' not in page.read_text():
            empty.append(m)
    assert not missing, f"public modules without an API page: {missing}"
    assert not empty, f"API pages that do not document their module: {empty}"


def test_no_page_links_outside_the_site(site):
    assert SITE_URL.startswith("https://") and SITE_URL.endswith("/"), "mkdocs.yml needs a site_url"
    root = site.resolve()
    base = urlsplit(SITE_URL).path  # the site's path where it is published, "/slider-chain/"
    bad = []
    for page in pages(site):
        text = page.read_text()
        for target in ATTR.findall(text):
            parts = urlsplit(target)
            if parts.scheme in ("mailto", "data", "javascript") or target.startswith("#") or not target:
                continue
            if target.startswith(SITE_URL):  # the page's canonical address: a page of this site
                resolved = (root / parts.path[len(base):]).resolve()
            elif parts.scheme or parts.netloc:
                bad.append(f"{page.relative_to(site)}: external link {target}")
                continue
            elif parts.path.startswith("/"):
                # the theme's 404 page links from the site's published root (it is served at any path)
                if page.name != "404.html" or not parts.path.startswith(base):
                    bad.append(f"{page.relative_to(site)}: absolute link {target}")
                    continue
                resolved = (root / parts.path[len(base):]).resolve()
                if not resolved.exists():
                    bad.append(f"404.html: broken link {target}")
            else:
                resolved = (page.parent / parts.path).resolve()
            if root not in (resolved, *resolved.parents):
                bad.append(f"{page.relative_to(site)}: link out of the site {target}")
        if "../shared" in text or "/work/shared" in text:
            bad.append(f"{page.relative_to(site)}: mentions the shared folder beside the repository")
    assert not bad, "links outside the repository:\n" + "\n".join(bad[:50])


def test_no_docs_source_links_outside_the_repository():
    bad = []
    for md in sorted((ROOT / "docs").rglob("*.md")):
        for i, line in enumerate(md.read_text().splitlines(), 1):
            if re.search(r"\]\((\.\./)+shared|/work/shared|\]\(https?://", line):
                bad.append(f"{md.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not bad, "links outside the repository in docs/:\n" + "\n".join(bad)


def test_generated_pages_are_there(site):
    for rel in ("architecture/index.html", "reproduction/full/index.html", "reproduction/quick/index.html",
                "results/files/index.html", "api/index.html"):
        assert (site / rel).is_file(), rel
    arch = (site / "architecture" / "index.html").read_text()
    assert "slider_env.physics.exact" in arch and "slider_chain_agents" in arch
