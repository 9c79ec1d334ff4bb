"""Train PPO from a named preset; every field can be overridden.

    python scripts/train.py quick                          # a small vector run for a CPU (minutes)
    python scripts/train.py quick-camera                   # a small camera_speed run for a CPU (about 10 minutes)
    python scripts/train.py vector-ff --device cuda --seed 1 --out runs/vff-1
    python scripts/train.py quick --total-steps 200000 --num-envs 64 --ppo.learning-rate 3e-4
    python scripts/train.py quick --resume runs/quick-seed0    # continue exactly where it stopped
    python scripts/train.py quick --resume runs/quick-seed0 --total-steps 2000000   # extend a run
    python scripts/train.py quick --overwrite                  # start runs/quick-seed0 over (else refused)
    python scripts/train.py quick --record                     # also evaluate and write RESULTS.md
    python scripts/train.py quick --final-eval-episodes 0      # skip the closing evaluation (default 200 episodes)
    torchrun --nproc-per-node=4 scripts/train.py vector-ff --distributed --num-envs 1024   # 4 GPUs of one host

Data-parallel training (gj_warp.ppo.distributed) runs one process per GPU under torchrun; on several
hosts, start on each: torchrun --nnodes=H --node-rank=h --nproc-per-node=G --rdzv-backend c10d
--rdzv-endpoint HOST:PORT scripts/train.py PRESET --distributed ...

Presets: vector-ff, vector-lstm, camera-saev-ff, camera-saev-lstm, camera-convae-ff, camera-convae-lstm,
camera_speed-saev-ff, camera_speed-saev-lstm, camera_speed-saev-ff-n4096, quick, quick-camera. Writes <out>/checkpoint.pt, best.pt (the checkpoint
whose deterministic policy joined most often in the evaluations every --best-every iterations; why:
gj_warp/ppo/best.py), metrics.jsonl, learning_curve.png and config.json.

Ctrl-C drops the iteration in progress, writes the checkpoint of the last completed one and exits 130 with one
line saying how to continue (--resume DIR; the result equals an uninterrupted run). Under torchrun nothing is
written at the interrupt: a distributed run resumes from its last periodic checkpoint (--checkpoint-every).
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path


def _interrupted_while_importing(signum, frame):  # Ctrl-C in the second of imports below: nothing started yet
    print("interrupted (Ctrl-C) before training began", file=sys.stderr)
    raise SystemExit(130)


def _run_as_a_command() -> bool:
    """Whether this process is the train command (scripts/train.py, gj-warp, python -m gj_warp.cli), not a test."""
    main = Path(getattr(sys.modules.get("__main__"), "__file__", "") or "")
    return main.name in ("train.py", "gj-warp") or main.parent.name == "cli"


# only over Python's own handler: a job started in the background keeps SIGINT ignored
if _run_as_a_command() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
    signal.signal(signal.SIGINT, _interrupted_while_importing)

import argparse  # noqa: E402  (after the handler: importing torch and warp takes about a second)
import shlex  # noqa: E402

import tyro  # noqa: E402
from torch.distributed.elastic.multiprocessing.errors import record  # noqa: E402

from gj_warp.cli import command_prefix  # noqa: E402
from gj_warp.config import parse_checked  # noqa: E402
from gj_warp.errors import ConfigError, GjWarpError  # noqa: E402
from gj_warp.ppo.distributed import check_launch, is_main_process, train_distributed  # noqa: E402
from gj_warp.ppo.presets import PRESETS  # noqa: E402
from gj_warp.ppo.outcome import TrainingInterrupted  # noqa: E402
from gj_warp.ppo.trainer import train  # noqa: E402


FINAL_EVAL_EPISODES = 200


def final_eval_episodes(argv: list[str]) -> tuple[int, list[str]]:
    """--final-eval-episodes N (0: off), kept out of TrainConfig since it changes what is printed, not the run,
    and the rest of ``argv``."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--final-eval-episodes", type=int, default=FINAL_EVAL_EPISODES)
    known, rest = parser.parse_known_args(argv)
    if known.final_eval_episodes < 0:
        raise ConfigError(f"--final-eval-episodes = {known.final_eval_episodes} is out of range; allowed: 0 (off) "
                          "or an int >= 1")
    return known.final_eval_episodes, rest


def parse_args(argv: list[str]):
    """(--final-eval-episodes, the TrainConfig) from this script's arguments: PRESET then overrides."""
    configs = {name: ((make.__doc__ or "").strip(), make()) for name, make in PRESETS.items()}
    episodes, rest = final_eval_episodes(argv)
    # checks run on the parsed config: a bad value is our one-line ConfigError, not a box naming tyro's wrapper
    return episodes, parse_checked(tyro.extras.overridable_config_cli, configs, use_underscores=False, args=rest)


@record  # under torchrun, a failing worker's error appears in torchrun's summary
def main() -> None:
    episodes, cfg = parse_args(sys.argv[1:])
    check_launch(cfg)
    result = train_distributed(cfg) if cfg.distributed else train(cfg)
    if not is_main_process():
        return
    print(result.summary_line(cfg.preset))
    if cfg.record and result.finished:
        from gj_warp.ppo.report import record_training

        command = command_prefix("train") + " " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        print(record_training(cfg, result, command))
    elif episodes and result.finished:  # the outcome without a second command (--record prints a fuller one)
        from gj_warp.ppo.report import final_evaluation

        print(final_evaluation(cfg, result.run_dir, episodes))


def cli() -> None:
    """``gj-warp train`` and ``python scripts/train.py``: main() as a program (bad input: one line, exit 1)."""
    if signal.getsignal(signal.SIGINT) is _interrupted_while_importing:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # the trainer's own Ctrl-C handling from here
    try:
        main()
    except GjWarpError as err:  # bad input: say what was expected, without a traceback
        sys.exit(f"error: {type(err).__name__}: {err}")
    except TrainingInterrupted as err:  # Ctrl-C: the last completed iteration is checkpointed; 130 = 128 + SIGINT
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a further Ctrl-C while this prints changes nothing
        print(err, file=sys.stderr)
        sys.exit(130)
    except KeyboardInterrupt:  # Ctrl-C before training began: nothing was trained
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print("interrupted (Ctrl-C) before training began", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    cli()
