"""The documentation is the repository's own: every reference resolves inside it, and every module has an API page."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CODE = sorted(
    path
    for folder in ("playground_env", "sb3_imagine", "examples", "scripts", "benchmarks", "tests")
    for path in (ROOT / folder).rglob("*")
    if path.suffix in (".py", ".sh", ".json", ".yml") and "__pycache__" not in path.parts
)
DOCUMENTS = sorted([ROOT / "README.md", ROOT / "RESULTS.md", ROOT / "CHANGELOG.md", ROOT / "Makefile", ROOT / "mkdocs.yml"])
PAGES = sorted((ROOT / "docs").rglob("*.md"))
# The developers' private notes, which are not part of the repository: nothing may send a reader there.
PRIVATE = re.compile(r"(?<![\w/.-])(?:spec/)?(?:imagine|sb3|playground)\.md\b|\bspec/\w+\.md")
DOCS_REFERENCE = re.compile(r"(?<![\w/.-])docs/[\w./-]*\w")
MARKDOWN_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def name(path: Path) -> str:
    return str(path.relative_to(ROOT))


@pytest.mark.parametrize("path", CODE + DOCUMENTS + PAGES, ids=name)
def test_no_reference_to_files_outside_the_repository(path):
    found = PRIVATE.findall(path.read_text()) if path != Path(__file__) else []
    assert found == [], f"{name(path)} refers to {found}: cite a paper section or a docs/ page instead"


@pytest.mark.parametrize("path", CODE + DOCUMENTS, ids=name)
def test_every_docs_reference_resolves(path):
    missing = [ref for ref in DOCS_REFERENCE.findall(path.read_text()) if not (ROOT / ref).exists()]
    assert missing == [], f"{name(path)} cites {missing}, which do not exist"


def test_the_code_cites_the_docs():
    cited = {ref for path in CODE for ref in DOCS_REFERENCE.findall(path.read_text())}
    assert {"docs/architecture.md", "docs/environment.md", "docs/departures.md"} <= cited


@pytest.mark.parametrize("path", [ROOT / "README.md", ROOT / "RESULTS.md", *PAGES], ids=name)
def test_relative_links_resolve(path):
    links = [link for link in MARKDOWN_LINK.findall(path.read_text()) if "://" not in link]
    missing = [link for link in links if not (path.parent / link).exists()]
    assert missing == [], f"{name(path)} links to {missing}"


def test_every_module_has_an_api_entry():
    documented = set(re.findall(r"^::: ([\w.]+)$", "\n".join(p.read_text() for p in PAGES), re.M))
    modules = {
        ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for package in ("playground_env", "sb3_imagine")
        for path in (ROOT / package).rglob("*.py")
    }
    assert modules - documented == set(), "add these modules to docs/api/"
    assert documented - modules == set(), "docs/api/ names modules that do not exist"


def test_the_site_lists_every_page():
    config = (ROOT / "mkdocs.yml").read_text()
    listed = set(re.findall(r":\s*([\w/-]+\.md)\s*$", config, re.M))
    assert listed == {name(page).removeprefix("docs/") for page in PAGES}
