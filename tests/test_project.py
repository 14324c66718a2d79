"""The project's own metadata agree with each other: the citation, the licence and the package."""

from __future__ import annotations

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
