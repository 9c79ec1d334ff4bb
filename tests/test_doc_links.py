"""Every relative link in the README, the front pages and docs/ reaches a file, and its #anchor a heading or id."""

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s]+)\)")
# Pages written on other branches of the same change; checked as soon as they exist.
PENDING = {"docs/ecosystem.md", "docs/sb3.md", "docs/commands.md", "docs/bad-input.md", "docs/study.md"}


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]|<[^>]+>", "", heading.strip().lower()).replace("_", "")
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors a markdown file offers: its headings' slugs (repeats numbered) and its <a id="..."> tags."""
    text = path.read_text()
    found, seen = set(re.findall(r'<a id="([^"]+)"', text)), {}
    for heading in re.findall(r"^#{1,6} (.+)$", re.sub(r"```.*?```", "", text, flags=re.S), flags=re.M):
        base = slug(heading)
        found.add(base if base not in seen else f"{base}-{seen[base]}")
        seen[base] = seen.get(base, 0) + 1
    return found


def markdown_files() -> list[Path]:
    """The tracked and new markdown files of the front door: README, RESULTS, BENCHMARKS and docs/."""
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.md"], cwd=REPO,
                            capture_output=True, text=True, check=True).stdout.split()
    return [REPO / p for p in listed if p in ("README.md", "RESULTS.md", "BENCHMARKS.md") or p.startswith("docs/")]


def test_every_relative_link_resolves():
    """No link to a missing file or anchor (web links and the pages of PENDING aside)."""
    broken = []
    for page in markdown_files():
        text = re.sub(r"```.*?```|`[^`\n]*`", "", page.read_text(), flags=re.S)
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target):
                continue
            file, _, anchor = target.partition("#")
            dest = (page.parent / file).resolve() if file else page
            if not dest.exists():
                if dest.relative_to(REPO).as_posix() not in PENDING:
                    broken.append(f"{page.relative_to(REPO)}: {target}")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                broken.append(f"{page.relative_to(REPO)}: {target} (no such anchor)")
    assert not broken, "\n".join(broken)


def test_the_slug_is_githubs():
    """A heading with digits, dots, parentheses and commas gets GitHub's anchor."""
    assert slug("5. Step order and reward (v0.2a, the reward of the published configurations)") == \
        "5-step-order-and-reward-v02a-the-reward-of-the-published-configurations"
