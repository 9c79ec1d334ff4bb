"""The front pages RESULTS.md and BENCHMARKS.md: the current claims in one table, then where the history lives.

The sections that scripts write (gj_warp.results.update_section) live in topic files, docs/results/<topic>.md and
docs/benchmarks/<topic>.md, each in the order it was made; a front page holds none, only a table of the claims
that stand now (docs/claims.json names their sections; every number in it is read from the section it links to)
and a list of the topic files. ``python -m gj_warp.results_index`` rewrites both front pages and the README's two
tables; update_section does the same after every write, so a front page is never behind its sections.
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from gj_warp.errors import ConfigError
from gj_warp.sections import atomic_write_text, locked, replace_section, sections


@dataclass(frozen=True)
class Topic:
    file: str                    # in the page's folder
    title: str
    about: str                   # one line: what its sections measure
    prefixes: tuple[str, ...]    # a new section goes to the topic with the longest prefix of its name


@dataclass(frozen=True)
class Page:
    name: str                    # the front page's file name, at the repository root
    folder: str                  # where its topic files are, relative to the front page
    title: str
    intro: str
    topics: tuple[Topic, ...]
    fallback: str                # the topic file of a new section whose name no prefix matches
    more: tuple[str, ...] = ()   # lines after the topic list


RESULTS_TOPICS = (
    Topic("default-task.md", "the default task",
          "the rewards measured with the baselines, and every run tried on the way to the default task",
          ("reward-", "learning-ablation")),
    Topic("vector.md", "vector observations: seed tables",
          "quick, vector-ff and vector-lstm over seeds on the default task", ("seeds-",)),
    Topic("camera-cpu.md", "camera learning on the CPU",
          "quick-camera: its seeds, budgets, views, memory and encoders",
          ("seeds-cpu-quick-camera", "learning-quick-camera", "train-quick-camera")),
    Topic("camera-gpu.md", "camera learning on one GPU",
          "camera_speed-saev-ff over seeds at 3M and 30M steps, under each change of the numerics",
          ("seeds-gpu-camera",)),
    Topic("runs.md", "single runs and evaluations",
          "train.py and evaluate.py records, most on the thesis' task before the default task", ("train-", "eval-")),
    Topic("encoders.md", "autoencoders and probes",
          "the trained SAEV and ConvAE encoders and the probes of their feature points", ("sae-", "probe-")),
    Topic("study.md", "the thesis study", "the study's sections (scripts/study.py)", ("study-",)),
)
BENCHMARKS_TOPICS = (
    Topic("notes.md", "notes", "how the tables were measured, and the issues' targets one by one, dated", ("notes",)),
    Topic("env.md", "environment, logging, gymnasium and SB3 faces",
          "vector env steps, episode logging, the gymnasium wrappers and SB3's VecEnv", ("env-", "logging-", "gym-",
                                                                                       "sb3-")),
    Topic("camera.md", "camera rendering",
          "frames/s of each traversal and layout, and camera-mode env steps", ("camera-",)),
    Topic("encoder.md", "state representation",
          "encoder images/s and autoencoder training throughput", ("sae-",)),
    Topic("training.md", "PPO training",
          "env-steps/s end to end and the update alone, per preset, shape and precision", ("train-", "update-")),
)
PAGES = {page.name: page for page in (
    Page("RESULTS.md", "docs/results", "Results",
         "What the learners and the encoders achieved, each number written by the command under its section. The "
         "thesis study, every configuration of the thesis compared on a GPU, is in progress: see "
         "[docs/study.md](docs/study.md). Intrusion steps: steps with the robot inside someone's 1.2 m personal space, "
         "mean over 1000 random episodes of the default task, per seed, beside the baselines straight and sfm.",
         RESULTS_TOPICS, "other.md",
         ("- [the guide that opened RESULTS.md until aca6471](docs/results/guide.md): the sections above as they were "
          "introduced, in the words of the time",
          "- [docs/learning](docs/learning/README.md): the rows and job files the seed tables were made from")),
    Page("BENCHMARKS.md", "docs/benchmarks", "Benchmarks",
         "How fast each part runs, each table written by `scripts/bench.py AREA --record` with its command and commit.",
         BENCHMARKS_TOPICS, "other.md",
         ("", "Isaac Lab and PufferLib: BENCHMARKS records no rate of theirs measured beside ours, so those anchors "
          "stay empty until one is.")),
)}
CLAIMS = "docs/claims.json"
MARKER = "<!-- front page written by python -m gj_warp.results_index: its sections live in {folder}/ -->"
README_TABLES = {"RESULTS.md": "claims-learning", "BENCHMARKS.md": "claims-speed"}


def front_page(path: str | os.PathLike) -> Page | None:
    """The Page that ``path`` is, when it is a generated front page (its marker line is in it), else None."""
    path = Path(path)
    page = PAGES.get(path.name)
    if page is None or not path.is_file():
        return None
    return page if MARKER.format(folder=page.folder) in path.read_text() else None


def route(front: Path, page: Page, name: str) -> Path:
    """The topic file of section ``name``: the one that holds it, else the one its name's prefix picks."""
    folder = front.parent / page.folder
    begin = f"<!-- BEGIN {name} -->"
    for path in sorted(folder.glob("*.md")):
        if begin in path.read_text():
            return path
    matches = [(len(p), t.file) for t in page.topics for p in t.prefixes if name.startswith(p)]
    return folder / (max(matches)[1] if matches else page.fallback)


def write_section(front: Path, page: Page, name: str, markdown: str) -> Path:
    """Write section ``name`` into its topic file (made with a header when new), then regenerate the front page."""
    target = route(front, page, name)
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        topic = next((t for t in page.topics if t.file == target.name), None)
        title, about = (topic.title, topic.about) if topic else ("other sections", "sections no topic's prefix names")
        with locked(target):
            if not target.exists():
                atomic_write_text(target, topic_header(front, page, title, about))
    replace_section(target, name, markdown, with_anchor=True)
    try:
        write_front_page(front)
    except ConfigError as e:  # the section is safe; what no longer fits is the claims list
        raise ConfigError(f"section {name} was written to {target}, but {front.name} was not rewritten: {e}") from e
    return target


def topic_header(front: Path, page: Page, title: str, about: str) -> str:
    """The first lines of a topic file: what it holds, and the way back to its front page."""
    back = os.path.relpath(front, front.parent / page.folder)
    return (f"# {page.title}: {title}\n\nWhat this file holds: {about}. The sections are written by code, in the "
            f"order they were made; the current claims are on the front page, [{page.name}]({back}).\n")


def all_sections(front: Path, page: Page) -> dict[str, tuple[str, str]]:
    """Every section of the page's topic files: name -> (topic file relative to the front page, body)."""
    found = {}
    for path in sorted((front.parent / page.folder).glob("*.md")):
        for name, body in sections(path.read_text()).items():
            found[name] = (f"{page.folder}/{path.name}", body)
    return found


def load_claims(root: Path, page: Page) -> list[dict]:
    """The page's claims from docs/claims.json (a missing file is no claims)."""
    path = root / CLAIMS
    return json.loads(path.read_text()).get(page.name, []) if path.exists() else []


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def tables(body: str) -> list[list[dict[str, str]]]:
    """The markdown tables of a section, each a list of rows keyed by the header's cells."""
    found, lines = [], body.splitlines()
    for i in range(len(lines) - 1):
        if lines[i].startswith("|") and re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", lines[i + 1].strip()):
            header, rows = _cells(lines[i]), []
            for line in lines[i + 2:]:
                if not line.startswith("|"):
                    break
                rows.append(dict(zip(header, _cells(line))))
            found.append(rows)
    return found


def cell(name: str, body: str, where: dict[str, str], column: str) -> str:
    """The one cell of ``column`` in the row whose cells equal ``where``, over all of a section's tables."""
    hits = [row[column] for rows in tables(body) for row in rows
            if column in row and all(row.get(k) == v for k, v in where.items())]
    if len(hits) != 1:
        raise ConfigError(f"{CLAIMS}: section {name} has {len(hits)} rows with {where} and a {column!r} column; "
                          "expected exactly one")
    return hits[0]


def short(number: str, unit: str) -> str:
    """'153,935' -> '153.9k': a table's count as a front page quotes it."""
    value = float(number.replace(",", ""))
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if value >= scale:
            return f"{value / scale:.4g}{suffix} {unit}"
    return f"{value:g} {unit}"


def seed_summary(name: str, body: str, label: str | None) -> dict[str, str]:
    """Success, intrusion steps, straight's and sfm's, and the seeds, from a seed table (gj_warp/seed_table.py)."""
    if label and f"**{label}**" not in body:
        raise ConfigError(f"{CLAIMS}: section {name} has no table labelled **{label}**")
    start = body.index(f"**{label}**") if label else 0
    rows = next((t for t in tables(body[start:]) if t and {"seed", "success", "intrusion steps"} <= t[0].keys()
                 and {"straight", "sfm"} <= {r["seed"] for r in t}), None)
    if rows is None:  # seed_table.py's layout: a row per seed, then straight's and sfm's
        raise ConfigError(f"{CLAIMS}: section {name} has no seed table" + (f" after **{label}**" if label else ""))
    seeds = [r for r in rows if r["seed"].isdigit()]
    by_name = {r["seed"]: r for r in rows}
    success = [float(r["success"]) for r in seeds]
    intrusion = [float(r["intrusion steps"]) for r in seeds]
    ids = [int(r["seed"]) for r in seeds]
    span = lambda lo, hi, f: f(lo) if f(lo) == f(hi) else f"{f(lo)}-{f(hi)}"  # noqa: E731
    return {"success": span(min(success) * 100, max(success) * 100, lambda v: f"{v:.4g}") + " %",
            "intrusion steps": span(min(intrusion), max(intrusion), lambda v: f"{v:.3g}"),
            "straight": f"{float(by_name['straight']['intrusion steps']):.3g}",
            "sfm": f"{float(by_name['sfm']['intrusion steps']):.3g}",
            "seeds": f"{ids[0]}-{ids[-1]}" if ids == list(range(ids[0], ids[-1] + 1)) else ", ".join(map(str, ids))}


def quoted(name: str, body: str, text: str) -> str:
    """``text`` as a claim gives it, checked to stand in the section (spacing aside): no number typed anew."""
    if " ".join(text.split()) not in " ".join(body.split()):
        raise ConfigError(f"{CLAIMS}: {text!r} is not in section {name}")
    return text


def value(found: dict, spec: dict) -> tuple[str, str]:
    """(the text of one speed claim's cell, the link it comes from) for a {section, row, column, unit} or
    {section, quote} entry of docs/claims.json."""
    name = spec["section"]
    if name not in found:
        raise ConfigError(f"{CLAIMS}: no section {name} in any topic file")
    where, body = found[name]
    if "quote" in spec:
        text = quoted(name, body, spec["quote"]) + (f" {spec['unit']}" if "unit" in spec else "")
    else:
        text = short(cell(name, body, spec["row"], spec["column"]), spec["unit"])
    return text, f"{where}#{name}"


def claims_table(root: Path, page: Page) -> str:
    """The page's claims as one markdown table, each row linking to the section its numbers come from."""
    found = all_sections(root / page.name, page)
    claims = load_claims(root, page)
    if page.name == "RESULTS.md":
        lines = ["| configuration | success | intrusion steps | straight | sfm | seeds | device |", "|" + "---|" * 7]
        for claim in claims:
            name = claim["section"]
            if name not in found:
                raise ConfigError(f"{CLAIMS}: no section {name} in any topic file")
            where, body = found[name]
            s = seed_summary(name, body, claim.get("table"))
            lines.append(f"| [{claim['configuration']}]({where}#{name}) | {s['success']} | {s['intrusion steps']} | "
                         f"{s['straight']} | {s['sfm']} | {s['seeds']} | {claim['device']} |")
        return "\n".join(lines)
    lines = ["| what | gj_warp | anchor | device |", "|---|---|---|---|"]
    for claim in claims:
        ours, link = value(found, claim["ours"])
        anchor_cell = "no number measured here"
        if "anchor" in claim:
            text, anchor_link = value(found, claim["anchor"])
            anchor_cell = f"{claim['anchor']['label']}: [{text}]({anchor_link})"
        elif "anchor_label" in claim:
            anchor_cell = f"{claim['anchor_label']}: no number measured here"
        lines.append(f"| {claim['what']} | [{ours}]({link}) | {anchor_cell} | {claim['device']} |")
    return "\n".join(lines)


def _sections(count: int) -> str:
    return f"{count} section" + ("" if count == 1 else "s")


def front_page_text(root: Path, page: Page) -> str:
    """The whole front page: marker, title, the claims table, the topic files with a link to each section."""
    found = all_sections(root / page.name, page)
    listed = [(t.file, t.title, t.about) for t in page.topics]
    if (root / page.folder / page.fallback).exists():
        listed.append((page.fallback, "other sections", "sections no topic's prefix names"))
    names: dict[str, list[str]] = {}
    for name, (where, _) in found.items():
        names.setdefault(where, []).append(f"[{name}]({where}#{name})")
    topics = [f"- [{title}]({page.folder}/{file}): {about} ({_sections(len(names.get(f'{page.folder}/{file}', [])))}"
              + (": " + ", ".join(names[f"{page.folder}/{file}"]) if f"{page.folder}/{file}" in names else "") + ")"
              for file, title, about in listed]
    return "\n".join([MARKER.format(folder=page.folder), f"# {page.title}", "", page.intro, "",
                      "## Where things stand", "", claims_table(root, page), "",
                      f"Each row links to the section it is read from; `{CLAIMS}` names those sections. "
                      "Rewritten by `python -m gj_warp.results_index` and after every recorded section.", "",
                      "## The sections, by topic", "", *topics, *page.more, ""])


def write_front_page(front: str | os.PathLike) -> None:
    """Rewrite a front page from its topic files and claims, and the README's table of it where there is one."""
    front = Path(front)
    page = PAGES[front.name]
    root = front.parent
    with locked(front):
        atomic_write_text(front, front_page_text(root, page))
    readme = root / "README.md"
    name = README_TABLES[page.name]
    if readme.is_file() and f"<!-- BEGIN {name} -->" in readme.read_text():
        replace_section(readme, name, claims_table(root, page))


def main(argv: list[str] | None = None) -> int:
    """Regenerate RESULTS.md and BENCHMARKS.md (and the README's tables) in ROOT (default: this checkout)."""
    args = sys.argv[1:] if argv is None else argv
    root = Path(args[0]) if args else Path(__file__).resolve().parent.parent
    for name in PAGES:
        if front_page(root / name) is None:
            print(f"error: {root / name} is not a generated front page (no marker line)", file=sys.stderr)
            return 1
        write_front_page(root / name)
        print(f"rewrote {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
