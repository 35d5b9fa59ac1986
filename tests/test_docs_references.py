"""The project stands on its own: what its code, presets and docs cite is in the repository.

Every ``docs/reference-protocol.md#anchor`` cited anywhere names an anchor that document defines, every
relative Markdown link of the README and docs/ resolves to a file here (and its ``#anchor`` to a heading or
``<a id>`` of that page), nothing points outside the repository, the README stays a front page (at most 250
lines) and docs/results/ holds one folder per study beside its index.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROTOCOL = ROOT / "docs" / "reference-protocol.md"


def tracked_text_files() -> list[Path]:
    """The repository's text files, this test file left out (its patterns are not citations)."""
    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    return [ROOT / n for n in names if n.endswith((".py", ".md", ".yaml", ".yml", ".sh", ".toml"))
            and (ROOT / n).is_file() and (ROOT / n).resolve() != Path(__file__).resolve()]


def anchors(markdown: str) -> set[str]:
    return set(re.findall(r'<a id="([a-z0-9-]+)"></a>', markdown))


def test_every_cited_protocol_section_exists():
    defined = anchors(PROTOCOL.read_text())
    assert {"hardening", "evaluation", "known-bugs", "timings", "incomplete-information"} <= defined
    cited = {}
    for path in tracked_text_files():
        for anchor in re.findall(r"reference-protocol\.md#([a-z0-9-]+)", path.read_text(errors="replace")):
            cited.setdefault(anchor, path.relative_to(ROOT))
        # "...md#evaluation and #narrow-road-evaluation": the further anchors of one citation
        for more in re.findall(r"reference-protocol\.md#[a-z0-9-]+((?:(?:,| and| to) #[a-z0-9-]+)+)",
                               path.read_text(errors="replace")):
            for anchor in re.findall(r"#([a-z0-9-]+)", more):
                cited.setdefault(anchor, path.relative_to(ROOT))
    missing = {a: str(p) for a, p in cited.items() if a not in defined}
    assert not missing, f"cited sections that docs/reference-protocol.md does not define: {missing}"
    assert len(cited) >= 15  # the code, presets and docs do cite it


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
RESULTS = ROOT / "docs" / "results"


def heading_anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives a page's headings (lower case, punctuation dropped, spaces to hyphens, a
    repeated heading numbered), plus its explicit ``<a id>`` anchors."""
    seen: dict[str, int] = {}
    found = anchors(markdown)
    for heading in re.findall(r"^#{1,6} +(.+?) *$", re.sub(r"^```.*?^```", "", markdown, flags=re.S | re.M), re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        found.add(slug if slug not in seen else f"{slug}-{seen[slug]}")
        seen[slug] = seen.get(slug, 0) + 1
    return found


def test_relative_links_of_the_docs_resolve():
    for doc in DOCS:
        for target, anchor in re.findall(r"\]\(([^)#\s]*)(?:#([^)\s]*))?\)", doc.read_text()):
            if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
                continue
            path = (doc.parent / target) if target else doc
            assert path.exists(), f"{doc.relative_to(ROOT)}: link to missing {target}"
            if anchor and path.suffix == ".md":
                assert anchor in heading_anchors(path.read_text()), \
                    f"{doc.relative_to(ROOT)}: {target or path.name} has no anchor #{anchor}"


def test_the_heading_anchors_are_github_s():
    page = ("# A page\n## Residual-adaptive collocation (`data.adaptive`)\n## What is tracked (MLflow)\n"
            "## Usage\n## Usage\n")
    assert {"a-page", "residual-adaptive-collocation-dataadaptive", "what-is-tracked-mlflow", "usage",
            "usage-1"} <= heading_anchors(page)


def test_the_readme_is_a_front_page():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250, f"README.md has {len(lines)} lines: move the depth to a docs page (at most 250)"
    docs = {p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")} | {"docs/results/README.md"}
    linked = set(re.findall(r"\]\((docs/[^)#\s]+)", "\n".join(lines)))
    assert docs <= linked, f"the README links no docs page {sorted(docs - linked)}"


def test_docs_results_is_one_folder_per_study_and_an_index():
    loose = [p.name for p in RESULTS.iterdir() if p.is_file() and p.name != "README.md"]
    assert not loose, f"docs/results/ holds files outside a study folder: {loose} (give each study a folder)"
    index = (RESULTS / "README.md").read_text()
    for study in sorted(p for p in RESULTS.iterdir() if p.is_dir()):
        assert (study / "README.md").is_file(), f"docs/results/{study.name}/ has no page (README.md)"
        assert f"({study.name}/README.md)" in index, f"the results index does not list {study.name}/"
        page = (study / "README.md").read_text()
        assert "```bash" in page, f"docs/results/{study.name}/README.md shows no command that reproduces it"
        for name in ("cells.csv", "spec.yaml"):
            if (study / name).is_file():
                assert f"]({name})" in page, f"docs/results/{study.name}/README.md does not link its {name}"
        assert not list(study.glob("*.yaml")) or [p.name for p in study.glob("*.yaml")] == ["spec.yaml"], \
            f"docs/results/{study.name}/: one spec a study (spec.yaml), merged when it ran in parts"


def test_nothing_points_outside_the_repository():
    outside = re.compile(r"\.\./shared|/work/|shared/spec")  # the development machine's paths, never a user's
    for path in tracked_text_files():
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            assert not outside.search(line), f"{path.relative_to(ROOT)}:{number} points outside the repository"
