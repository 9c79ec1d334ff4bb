"""scripts/sweep.py's stop at the budget."""

import signal
import sys
import time

from conftest import load_script

CHILD = """
import sys, time
open(sys.argv[1], "w").write("started")
try:
    time.sleep(60)
except KeyboardInterrupt:
    open(sys.argv[1], "w").write("interrupted")
"""


def test_the_budget_ctrl_c_reaches_a_run_started_with_sigint_ignored(tmp_path):
    """A run gets the budget's Ctrl-C (and can checkpoint) even when the sweep itself ignores SIGINT."""
    sweep = load_script("sweep")
    flag = tmp_path / "flag"
    # What a shell gives a job it starts in the background: SIGINT ignored, inherited by every child.
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        started = time.time()
        status, _ = sweep._train([sys.executable, "-c", CHILD, str(flag)], started + 3.0)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert status is None and flag.read_text() == "interrupted"
