"""Generated markdown sections: replaced in place, appended when new, and never lost to a concurrent writer."""

import multiprocessing
import re
from pathlib import Path

import pytest

from gj_warp.errors import StorageError
from gj_warp.results import markdown_table, update_section


def test_section_is_replaced_in_place_and_new_ones_appended(tmp_path):
    """A second write of a section replaces its body between the markers; other text stays as it was."""
    path = tmp_path / "R.md"
    update_section(path, "a", "first", title="Results")
    update_section(path, "b", "bee")
    update_section(path, "a", "second")
    assert path.read_text() == ("# Results\n\n<!-- BEGIN a -->\nsecond\n<!-- END a -->\n\n"
                                "<!-- BEGIN b -->\nbee\n<!-- END b -->\n")
    with pytest.raises(ValueError, match="section name must be letters"):
        update_section(path, "a b", "x")


def _writer(path, worker):
    for i in range(15):
        update_section(path, f"w{worker}-{i}", f"worker {worker} write {i}")


def test_concurrent_writers_keep_every_section(tmp_path):
    """Six processes each append 15 sections at once: all 90 are in the file afterwards."""
    path = tmp_path / "R.md"
    path.write_text("# Results\n")
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(path, w)) for w in range(6)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    text = path.read_text()
    missing = [f"w{w}-{i}" for w in range(6) for i in range(15) if f"<!-- BEGIN w{w}-{i} -->" not in text]
    assert not missing and all(p.exitcode == 0 for p in procs)


def test_markdown_table_formats_numbers():
    """Floats to 4 significant digits (thousands separated when large), ints with separators."""
    table = markdown_table([{"a": 1234567, "b": 0.123456, "c": 123456.7}])
    assert table.splitlines()[2] == "| 1,234,567 | 0.1235 | 123,457 |"


def test_device_name_of_the_cpu_names_model_instruction_set_and_threads():
    """A CPU row names the CPU's model (/proc/cpuinfo's first 'model name'), torch's instruction set and its threads."""
    import torch

    from gj_warp.results import device_name

    cpuinfo = Path("/proc/cpuinfo")
    models = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines()
              if line.startswith("model name")] if cpuinfo.exists() else []
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        name = device_name("cpu")
    finally:
        torch.set_num_threads(threads)
    assert name.endswith(f" ({torch.backends.cpu.get_cpu_capability()}), 1 torch threads")
    if models:
        assert name.startswith(models[0] + " (")


def test_a_section_into_a_folder_that_refuses_files_is_one_storage_error(tmp_path):
    """update_section below a file (no lock file can be made beside RESULTS.md): StorageError naming it."""
    (tmp_path / "file").write_text("x")
    with pytest.raises(StorageError, match=re.escape(f"cannot write {tmp_path / 'file' / 'RESULTS.md'}: Not a directory")):
        update_section(tmp_path / "file" / "RESULTS.md", "s", "text")
