"""The scripts on bad input (replay, rollout, snapshot, train, bench, evaluate, study): one
`error: <ErrorType>: <message>` line, exit 1."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gj_warp import EnvConfig, GroupJoinEnv
from gj_warp.episodes import EpisodeRecorder

SCRIPTS = Path(__file__).resolve().parent.parent / "scripts"


def run_script(name, *args, cwd=None):
    """(exit status, stdout, stderr) of ``python scripts/<name> args``."""
    done = subprocess.run([sys.executable, str(SCRIPTS / name), *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=300, check=False)
    return done.returncode, done.stdout, done.stderr


def error_line(stderr):
    """The one error line (Warp's note about a missing CUDA driver aside); fails on a traceback."""
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip() and not line.startswith("Warp CUDA")]
    assert len(lines) == 1, stderr
    return lines[0]


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    """A finished log of one env with two 20-step episodes."""
    path = tmp_path_factory.mktemp("log") / "episodes.mcap"
    env = GroupJoinEnv(EnvConfig(num_envs=1, episode_steps=20), device="cpu")
    actions = torch.tensor([[0.6, -0.2]])
    with EpisodeRecorder(path, env) as rec:
        env.reset(seed=3)
        rec.start()
        for _ in range(40):
            rec.record_step(actions, *env.step(actions)[1:])
    return path


def test_replay_refuses_files_that_are_not_episode_logs(tmp_path):
    """Text, empty, random, missing and directory inputs: one EpisodeLogError line naming the file, exit 1."""
    (tmp_path / "notes.txt").write_text("hello\n")
    (tmp_path / "empty.mcap").write_bytes(b"")
    (tmp_path / "random.mcap").write_bytes(bytes(range(256)) * 8)
    (tmp_path / "dir.mcap").mkdir()
    not_mcap = "is damaged: it does not start with the MCAP magic bytes (not an MCAP file)"
    cases = {"notes.txt": not_mcap, "empty.mcap": not_mcap, "random.mcap": not_mcap,
             "missing.mcap": ": No such file or directory", "dir.mcap": ": Is a directory"}
    for name, expected in cases.items():
        status, _, stderr = run_script("replay.py", tmp_path / name)
        line = error_line(stderr)
        assert status == 1
        assert line.startswith("error: EpisodeLogError: ") and str(tmp_path / name) in line and line.endswith(expected), line


def test_replay_checks_columns_before_writing_anything(small_log, tmp_path):
    """--columns 0 is refused with a ConfigError line, and no MP4 or PNG is left behind."""
    status, _, stderr = run_script("replay.py", small_log, "--columns", "0", "--out", tmp_path / "out")
    assert status == 1
    assert error_line(stderr) == "error: ConfigError: --columns = 0 is out of range; allowed: an int >= 1 (states in the strip)"
    assert not (tmp_path / "out").exists()


def test_replay_refuses_an_episode_outside_the_listing(small_log):
    """--episode 5 of a two-episode log names the allowed range in one line."""
    status, stdout, stderr = run_script("replay.py", small_log, "--episode", "5", "--no-render")
    assert status == 1 and "| 1 |" in stdout  # the listing came first
    assert error_line(stderr) == "error: ConfigError: --episode = 5 is out of range; allowed: [0, 2) (the listing)"


def test_replay_reports_a_damaged_log_in_one_warning_line(small_log, tmp_path):
    """A cut log lists its intact episode after one `warning:` line (no Python warning text), exit 0."""
    cut = tmp_path / "cut.mcap"
    data = small_log.read_bytes()
    cut.write_bytes(data[: len(data) // 2 + 200])
    status, stdout, stderr = run_script("replay.py", cut, "--no-render")
    assert status == 0, stderr
    assert "Traceback" not in stderr
    warned = [line for line in stderr.splitlines() if line.startswith("warning: ")]
    assert len(warned) == 1 and "is damaged" in warned[0] and "UserWarning" not in stderr
    assert "| 0 |" in stdout


@pytest.mark.parametrize("args, expected", [
    (["nosuch"], ("ConfigError: policy 'nosuch' is not a baseline; choose one of 'random', 'sfm', 'straight', "
                  "'straight@V', 'linger@D'")),
    (["sfm", "--num-envs", "0"], "ConfigError: EnvConfig.num_envs = 0 is out of range; allowed: [1, 16777216]"),
    (["sfm", "--log-envs", "1"],
     "ConfigError: --log-envs needs --out DIR (the log is written to DIR/episodes.mcap)"),
    (["sfm", "--log-envs", "-1"],
     "ConfigError: --log-envs = -1 is out of range; allowed: 0 (no log) or an int >= 1"),
    (["sfm", "--episodes", "0"], "ConfigError: --episodes = 0 is out of range; allowed: an int in [1, 1000000]"),
    (["sfm", "--episodes", "-1"], "ConfigError: --episodes = -1 is out of range; allowed: an int in [1, 1000000]"),
])
def test_rollout_refuses_bad_flags_in_one_line(args, expected):
    """Unknown policy, no envs, a log without --out, no episodes: one pinned error line, exit 1."""
    status, stdout, stderr = run_script("rollout.py", *args)
    assert status == 1
    assert error_line(stderr) == f"error: {expected}"
    assert "success rate" not in stdout


def test_rollout_refuses_an_out_that_is_a_file(tmp_path):
    """--out naming a file (or a path under one) is refused before any env is stepped."""
    (tmp_path / "file").write_text("x")
    for out in (tmp_path / "file", tmp_path / "file" / "sub"):
        status, _, stderr = run_script("rollout.py", "sfm", "--log-envs", "1", "--out", out)
        assert status == 1
        assert error_line(stderr) == (f"error: ConfigError: --out {str(out)!r} must be a directory (or a new path); "
                                      f"{str(tmp_path / 'file')!r} is a file")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc, where no directory can be made")
def test_rollout_names_an_out_it_cannot_create():
    """An --out in /proc (no directory can be made there): one ConfigError line naming --out, exit 1."""
    status, _, stderr = run_script("rollout.py", "sfm", "--log-envs", "1", "--out", "/proc/gj_warp_rollout")
    assert status == 1
    assert error_line(stderr) == ("error: ConfigError: --out '/proc/gj_warp_rollout' must be a directory gj_warp "
                                  "can create or write to: No such file or directory")


def test_rollout_points_checkpoints_to_evaluate(tmp_path):
    """A checkpoint path is refused with a pointer to scripts/evaluate.py (the docstring says so too)."""
    status, _, stderr = run_script("rollout.py", tmp_path)
    assert status == 1
    assert error_line(stderr) == (f"error: ConfigError: policy {str(tmp_path)!r} is a file or directory; rollout.py "
                                  "runs the baselines ('random', 'sfm', 'straight', 'straight@V', 'linger@D'): score a "
                                  "checkpoint with scripts/evaluate.py")
    assert "scripts/evaluate.py" in (SCRIPTS.parent / "gj_warp" / "cli" / "rollout.py").read_text().split('"""')[1]


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message for a machine without CUDA")
def test_rollout_without_a_gpu_names_the_device():
    """--device cuda on a machine without CUDA: one ConfigError line that suggests the CPU."""
    status, _, stderr = run_script("rollout.py", "sfm", "--device", "cuda")
    assert status == 1
    assert error_line(stderr) == ("error: ConfigError: device 'cuda' asked for CUDA, but no CUDA device is available "
                                  "(use device='cpu')")


def test_replay_gets_past_a_damaged_log_record(small_log, tmp_path):
    """A flipped bit in the gj_warp.log record: replay.py lists, renders and re-simulates both episodes, exit 0."""
    from gj_warp.episodes.reader import _records

    data = bytearray(small_log.read_bytes())
    pos = 8
    for opcode, body, end in _records(bytes(data), 8):
        if opcode == 0x0C and b"gj_warp.log" in body[:20]:
            data[(pos + end) // 2] ^= 0x10
            break
        pos = end
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    status, stdout, stderr = run_script("replay.py", damaged, "--episode", "1", "--resimulate-all", "--out", tmp_path)
    assert status == 0, stderr
    assert "Traceback" not in stderr and "('gj_warp.log') fails its CRC check" in stderr
    assert "| 1 |" in stdout and stdout.count(": exact;") == 2
    assert len(list(tmp_path.glob("damaged_1_env0_ep1.*"))) == 2


def test_replay_keeps_an_earlier_render_unless_told_to_overwrite(small_log, tmp_path):
    """A second render to the same --out: one ConfigError line naming both files, nothing on stdout, exit 1, files
    untouched; with --overwrite it writes them again, exit 0, and leaves no temporary behind."""
    status, _, stderr = run_script("replay.py", small_log, "--out", tmp_path)
    assert status == 0, stderr
    video, strip = tmp_path / "episodes_0_env0_ep0.mp4", tmp_path / "episodes_0_env0_ep0.png"
    assert video.stat().st_size > 0 and strip.read_bytes().startswith(b"\x89PNG")
    video.write_bytes(b"mine")
    strip.write_bytes(b"mine too")
    status, stdout, stderr = run_script("replay.py", small_log, "--out", tmp_path)
    assert status == 1 and stdout == ""
    assert error_line(stderr) == (f"error: ConfigError: {video} and {strip} already exist; pass --overwrite to "
                                  "replace them, or another --out")
    assert video.read_bytes() == b"mine" and strip.read_bytes() == b"mine too"
    status, stdout, stderr = run_script("replay.py", small_log, "--out", tmp_path, "--overwrite")
    assert status == 0, stderr
    assert video.stat().st_size > 100 and strip.read_bytes().startswith(b"\x89PNG") and f"wrote {video}" in stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == [video.name, strip.name]


def test_snapshot_keeps_an_existing_png_unless_told_to_overwrite(tmp_path):
    """scripts/snapshot.py onto an existing file: one ConfigError line naming it, exit 1, the file untouched."""
    mine = tmp_path / "s.png"
    mine.write_bytes(b"mine")
    status, _, stderr = run_script("snapshot.py", "--num-envs", "1", "--size", "16", "--out", mine)
    assert status == 1 and mine.read_bytes() == b"mine"
    assert error_line(stderr) == (f"error: ConfigError: {mine} already exists; pass --overwrite to replace it, "
                                  "or another --out")


def test_snapshot_names_an_out_it_cannot_write(tmp_path):
    """An --out below a file (no directory can be made there): one ConfigError line naming --out, exit 1."""
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "s.png"
    status, _, stderr = run_script("snapshot.py", "--num-envs", "1", "--size", "16", "--out", out)
    assert status == 1
    assert error_line(stderr) == (f"error: ConfigError: --out {str(out)!r} must be a PNG path "
                                  "gj_warp can create or write to: File exists")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc, where no directory can be made")
def test_replay_names_an_out_it_cannot_write(small_log):
    """An --out in /proc (a directory, but none can be made in it): one ConfigError line naming --out, exit 1."""
    status, _, stderr = run_script("replay.py", small_log, "--out", "/proc/gj_warp_render")
    assert status == 1
    assert error_line(stderr) == ("error: ConfigError: --out '/proc/gj_warp_render' must be a directory gj_warp can "
                                  "create or write to: No such file or directory")


def test_snapshot_refuses_bad_input_in_one_line(tmp_path):
    """scripts/snapshot.py --num-envs 0 names EnvConfig.num_envs and its range in one line, exit 1, no PNG."""
    status, _, stderr = run_script("snapshot.py", "--num-envs", "0", "--out", tmp_path / "s.png")
    assert status == 1 and not (tmp_path / "s.png").exists()
    assert error_line(stderr) == "error: ConfigError: EnvConfig.num_envs = 0 is out of range; allowed: [1, 16777216]"


@pytest.mark.parametrize("args,expected", [
    (("--num-envs", "0"), "error: ConfigError: EnvConfig.num_envs = 0 is out of range; allowed: [1, 16777216]"),
    (("--ppo.gamma", "2"), "error: ConfigError: PPOConfig.gamma = 2.0 is out of range; allowed: [0, 1]"),
    (("--log-episodes", "500"),
     "error: ConfigError: TrainConfig.log_episodes = 500 is out of range; allowed: [0, num_envs=128]"),
])
def test_train_names_the_bad_field_in_one_line(tmp_path, args, expected):
    """train.py with a value its config refuses: our one ConfigError line naming the field (no tyro box), exit 1."""
    status, _, stderr = run_script("train.py", "quick", "--out", tmp_path / "run", *args)
    assert status == 1 and error_line(stderr) == expected
    assert not (tmp_path / "run").exists()


def test_checks_deferred_holds_back_config_checks_until_run_checks():
    """Inside checks_deferred() a bad EnvConfig is built; run_checks() then raises the ConfigError it would have."""
    from gj_warp.config import checks_deferred, run_checks
    from gj_warp.errors import ConfigError
    from gj_warp.ppo.presets import quick

    with checks_deferred():
        cfg = quick().replace(env=EnvConfig(num_envs=0))
    with pytest.raises(ConfigError, match=r"^EnvConfig\.num_envs = 0 is out of range"):
        run_checks(cfg)
    with pytest.raises(ConfigError, match=r"^EnvConfig\.num_envs = 0 is out of range"):
        EnvConfig(num_envs=0)  # outside, the check runs at construction as always


def test_bench_train_refuses_zero_iterations():
    """bench.py train --iterations 0 is refused by name (it divided by zero after training)."""
    status, _, stderr = run_script("bench.py", "train", "--iterations", "0")
    assert status == 1 and error_line(stderr) == "error: ConfigError: --iterations = 0 is out of range; allowed: an int >= 1"


@pytest.mark.parametrize("script,args,expected", [
    ("evaluate.py", ("straight", "--episodes", "0"),
     "error: ConfigError: EvaluateArgs.episodes = 0 is out of range; allowed: an int in [1, 1000000]"),
    ("study.py", ("--seeds", "1"),
     "error: ConfigError: StudyConfig.seeds = 1 is out of range; allowed: [3, 1000] (2 only at the tiny size)"),
])
def test_config_checks_end_in_one_line_in_every_script(script, args, expected):
    """evaluate.py and study.py run their config checks after parsing: one ConfigError line, exit 1 (not a tyro box)."""
    status, _, stderr = run_script(script, *args)
    assert status == 1 and error_line(stderr) == expected


@pytest.mark.parametrize("args,expected", [
    (("--size", "0"), "error: ConfigError: --size = 0 is out of range; allowed: an int in [16, 4,096]"),
    (("--size", "-1"), "error: ConfigError: --size = -1 is out of range; allowed: an int in [16, 4,096]"),
    (("--size", "100000"), "error: ConfigError: --size = 100000 is out of range; allowed: an int in [16, 4,096]"),
    (("--columns", "0"), "error: ConfigError: --columns = 0 is out of range; allowed: an int in [1, 64]"),
    (("--num-envs", "1024", "--size", "4096"),
     "error: ConfigError: --num-envs 1024 views of --size 4096 make a picture of about 144.0 GiB; allowed: 1 GiB"),
])
def test_snapshot_refuses_sizes_out_of_range_in_one_line(tmp_path, args, expected):
    """snapshot.py --size 0/-1/100000 and --columns 0 (tracebacks, or 27.9 GiB tried) and a picture past 1 GiB: one
    ConfigError line, exit 1, no PNG."""
    status, _, stderr = run_script("snapshot.py", *args, "--out", tmp_path / "s.png")
    assert status == 1 and error_line(stderr) == expected and not (tmp_path / "s.png").exists()
