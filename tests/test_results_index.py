"""RESULTS.md and BENCHMARKS.md as generated front pages: sections routed to topic files, claims read from them."""

import json
import re
from pathlib import Path

import pytest

from gj_warp.errors import ConfigError
from gj_warp.results import section_path, update_section
from gj_warp.results_index import MARKER, PAGES, README_TABLES, claims_table, front_page_text

REPO = Path(__file__).resolve().parents[1]
SEED_TABLE = """### a made-up seed table

| seed | success | return | intrusion steps |
|---|---|---|---|
| 0 | 1 | 2.0 | 1.232 |
| 1 | 0.95 | 1.9 | 2.31 |
| straight | 1 | 0.8 | 10.87 |
| sfm | 1 | -0.26 | 15.7 |
"""


def _front(tmp_path: Path, name: str = "RESULTS.md") -> Path:
    front = tmp_path / name
    front.write_text(MARKER.format(folder=PAGES[name].folder) + "\n")
    return front


def test_a_section_lands_where_it_lives_else_by_its_longest_prefix_and_the_front_page_follows(tmp_path):
    """An old section is rewritten in its topic file; a new one goes by prefix (longest wins), else to other.md."""
    front = _front(tmp_path)
    topics = tmp_path / "docs" / "results"
    topics.mkdir(parents=True)
    (topics / "camera-cpu.md").write_text("# camera\n\n<!-- BEGIN seeds-x -->\nold\n<!-- END seeds-x -->\n")
    update_section(front, "seeds-x", "new")
    update_section(front, "seeds-gpu-camera-y", "camera")
    update_section(front, "seeds-z", "vector")
    update_section(front, "zzz", "other")
    assert "<!-- BEGIN seeds-x -->\nnew\n<!-- END seeds-x -->" in (topics / "camera-cpu.md").read_text()
    camera_gpu = (topics / "camera-gpu.md").read_text()
    assert '<a id="seeds-gpu-camera-y"></a>\n<!-- BEGIN seeds-gpu-camera-y -->\ncamera' in camera_gpu
    assert "<!-- BEGIN seeds-z -->\nvector" in (topics / "vector.md").read_text()
    assert "<!-- BEGIN zzz -->\nother" in (topics / "other.md").read_text()
    text = front.read_text()
    assert "<!-- BEGIN" not in text and text.startswith(MARKER.format(folder="docs/results"))
    assert "(1 section: [seeds-gpu-camera-y](docs/results/camera-gpu.md#seeds-gpu-camera-y))" in text
    assert "- [other sections](docs/results/other.md)" in text
    assert section_path(front, "seeds-x") == topics / "camera-cpu.md"


def test_a_file_without_the_marker_keeps_its_sections_itself(tmp_path):
    """A RESULTS.md that is not a generated front page (a test's, a study's) is written as before."""
    path = tmp_path / "RESULTS.md"
    update_section(path, "seeds-a", "body", title="Results")
    assert path.read_text() == "# Results\n\n<!-- BEGIN seeds-a -->\nbody\n<!-- END seeds-a -->\n"
    assert section_path(path, "seeds-a") == path and not (tmp_path / "docs").exists()


def test_the_claims_table_reads_its_numbers_from_the_seed_table_it_links_to(tmp_path):
    """Row worked from SEED_TABLE (95-100 %, 1.23-2.31, 10.9, 15.7, 0-1); a section losing its table keeps the write."""
    front = _front(tmp_path)
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "claims.json").write_text(json.dumps({"RESULTS.md": [
        {"section": "seeds-q", "configuration": "q", "device": "a CPU"}]}))
    update_section(front, "seeds-q", SEED_TABLE)
    row = "| [q](docs/results/vector.md#seeds-q) | 95-100 % | 1.23-2.31 | 10.9 | 15.7 | 0-1 | a CPU |"
    assert row in front.read_text().splitlines()
    topic = tmp_path / "docs" / "results" / "vector.md"
    message = (f"section seeds-q was written to {topic}, but RESULTS.md was not rewritten: "
               "docs/claims.json: section seeds-q has no seed table")
    with pytest.raises(ConfigError, match=re.escape(message)):
        update_section(front, "seeds-q", "no table now")
    assert "<!-- BEGIN seeds-q -->\nno table now" in topic.read_text() and row in front.read_text().splitlines()


def test_a_speed_claim_quotes_only_what_its_section_says(tmp_path):
    """A speed cell comes from one table row (153,935 -> 153.9k); a quote missing from its section is refused."""
    front = _front(tmp_path, "BENCHMARKS.md")
    update_section(front, "train-a", "| preset | env-steps/s |\n|---|---|\n| p | 153,935 |\n| q | 9 |")
    claims = {"BENCHMARKS.md": [{"what": "training", "device": "a GPU",
                                 "ours": {"section": "train-a", "row": {"preset": "p"}, "column": "env-steps/s",
                                          "unit": "env-steps/s"},
                                 "anchor": {"label": "naive", "section": "train-a", "quote": "12.3M"}}]}
    (tmp_path / "docs" / "claims.json").write_text(json.dumps(claims))
    with pytest.raises(ConfigError, match=re.escape("docs/claims.json: '12.3M' is not in section train-a")):
        claims_table(tmp_path, PAGES["BENCHMARKS.md"])
    claims["BENCHMARKS.md"][0]["anchor"]["quote"] = "| 9 |"
    (tmp_path / "docs" / "claims.json").write_text(json.dumps(claims))
    assert claims_table(tmp_path, PAGES["BENCHMARKS.md"]).splitlines()[2] == (
        "| training | [153.9k env-steps/s](docs/benchmarks/training.md#train-a) | "
        "naive: [| 9 |](docs/benchmarks/training.md#train-a) | a GPU |")


@pytest.mark.parametrize("name", sorted(PAGES))
def test_the_committed_front_pages_and_readme_tables_are_as_generated(name):
    """RESULTS.md, BENCHMARKS.md and the README's tables equal what python -m gj_warp.results_index writes."""
    assert (REPO / name).read_text() == front_page_text(REPO, PAGES[name])
    table, block = claims_table(REPO, PAGES[name]), README_TABLES[name]
    assert f"<!-- BEGIN {block} -->\n{table}\n<!-- END {block} -->" in (REPO / "README.md").read_text()


def test_every_row_and_job_file_of_docs_learning_is_in_its_index():
    """docs/learning/README.md has a line for each jsonl and job file there."""
    folder = REPO / "docs" / "learning"
    index = (folder / "README.md").read_text()
    missing = [p.name for p in sorted(folder.iterdir())
               if p.suffix in (".jsonl", ".txt") and f"]({p.name})" not in index]
    assert not missing


def _front_writer(front, worker):
    for i in range(5):
        update_section(front, f"seeds-w{worker}-{i}", f"worker {worker} write {i}")


def test_concurrent_writers_to_a_front_page_keep_every_section_and_the_front_page_lists_them_all(tmp_path):
    """Four processes each add 5 sections through the front page at once: all 20 are in vector.md and linked."""
    import multiprocessing

    front = _front(tmp_path)
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_front_writer, args=(front, w)) for w in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    names = [f"seeds-w{w}-{i}" for w in range(4) for i in range(5)]
    topic, text = (tmp_path / "docs" / "results" / "vector.md").read_text(), front.read_text()
    assert all(p.exitcode == 0 for p in procs)
    assert [n for n in names if f"<!-- BEGIN {n} -->" not in topic or f"(docs/results/vector.md#{n})" not in text] == []
