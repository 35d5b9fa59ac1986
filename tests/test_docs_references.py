"""The project stands on its own: what its code, presets and docs cite is in the repository.

Every ``docs/reference-protocol.md#anchor`` cited anywhere names an anchor that document defines, every
relative Markdown link of the README and docs/ resolves to a file here, and nothing points outside the
repository.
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


def test_relative_links_of_the_docs_resolve():
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", doc.read_text()):
            if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
                continue
            assert (doc.parent / target).exists(), f"{doc.relative_to(ROOT)}: link to missing {target}"


def test_nothing_points_outside_the_repository():
    outside = re.compile(r"\.\./shared|/work/|shared/spec")  # the development machine's paths, never a user's
    for path in tracked_text_files():
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            assert not outside.search(line), f"{path.relative_to(ROOT)}:{number} points outside the repository"
