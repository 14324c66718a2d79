"""The project's own metadata agree with each other: the citation, the licence and the package."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
PAPER_DOI = "10.1177/1059712321994685"


def test_citation_cites_this_version_and_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert str(cff["version"]) == project["version"]  # bump both together
    assert cff["message"] and cff["title"].startswith(project["name"]) and cff["authors"]
    (paper,) = cff["references"]
    assert paper["doi"] == PAPER_DOI and paper["year"] == 2022
    assert [a["family-names"] for a in paper["authors"]] == ["Pagliuca", "Nolfi"]
    assert PAPER_DOI in (ROOT / "README.md").read_text()


def test_licence_is_the_one_the_citation_names():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert cff["license"] == project["license"] == "MIT"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License\n")


# ------------------------------------------------------------------------------------- docs
def _documented_columns(section: str) -> list[str]:
    """The first column of the table under `## `<section>`` in docs/run-directory.md."""
    text = (ROOT / "docs" / "run-directory.md").read_text()
    body = text.split(f"## `{section}`", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| `([a-z_]+)` \|", body, flags=re.M)


def test_the_documented_columns_are_the_ones_runs_write(tmp_path):
    """docs/run-directory.md listed 9 generations.csv columns and 3 variation.csv ones."""
    from coevolve import rundir
    from coevolve.records import RunRecorder

    RunRecorder(tmp_path, "walker", "tanh").resume(0, 0)  # a new run's headers
    for name, columns in ((rundir.GENERATIONS, rundir.GENERATION_COLUMNS),
                          (rundir.VARIATION, rundir.VARIATION_COLUMNS)):
        written = (tmp_path / name).read_text().splitlines()[0].split(",")
        assert _documented_columns(name) == list(columns) == written, name


def test_docs_cite_only_what_the_repository_holds():
    """Docstrings and docs cited the team's design page and its descriptions of the released
    code, which are not in the repository: every docs/*.md named exists, and nothing names those
    notes."""
    private = ["DESIGN" + ".md", "reference" + "/", "es-" + "network", "simulation" + ".md",
               "paper" + ".md"]
    texts = [p for top in ("coevolve", "analysis", "hydra_plugins", "docs", "tests", "bench")
             for p in (ROOT / top).rglob("*") if p.suffix in (".py", ".md", ".yaml")
             and "results" not in p.relative_to(ROOT).parts[:2]]
    for path in [*texts, ROOT / "README.md", ROOT / "Makefile"]:
        text = path.read_text()
        for name in private:
            assert name not in text, f"{path.relative_to(ROOT)} cites {name}"
        for cited in re.findall(r"\bdocs/[\w/-]+\.md\b", text):
            assert (ROOT / cited).is_file(), f"{path.relative_to(ROOT)} cites {cited}"


def test_the_budgets_are_listed_where_a_user_looks():
    budgets = sorted(p.stem for p in (ROOT / "coevolve" / "conf" / "budget").glob("*.yaml"))
    for doc in ("README.md", "docs/running.md"):
        listed = re.search(r"`budget=([a-z|]+)`", (ROOT / doc).read_text()).group(1)
        assert sorted(listed.split("|")) == budgets, doc
