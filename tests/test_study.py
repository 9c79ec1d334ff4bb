"""The study: aggregation over seeds (hand-worked), the plan, resume/skip and the time budget of the runner,
the training configs it derives, and scripts/study.py --quick --tiny end to end on the CPU."""

import json
import math
import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from gj_warp.errors import ConfigError
from gj_warp.ppo.presets import preset
from gj_warp.study import THESIS_CONFIGS, StudyConfig, quick_size, study_size, tiny_size
from gj_warp.study.aggregate import MeanStd, mean_std, per_seed_relative, reference_caveat, study_groups, summarise
from gj_warp.study.plan import Step, plan, prerequisites
from gj_warp.study.markers import MARKER, read_marker
from gj_warp.study.runner import run_steps
from gj_warp.study.training import run_training_step, sae_checkpoint, train_config

REPO = Path(__file__).resolve().parent.parent


def test_reference_caveat_needs_the_reference_two_standard_errors_above_random():
    """Reference returns [1, 2, 3]: mean 2, 2·SE = 2/√3 ≈ 1.155; random 0.5 is clearly below, 1.0 is not."""
    reference = mean_std([1, 2, 3])
    assert reference_caveat(reference, 0.5) == ""  # margin 1.5 > 1.155
    assert reference_caveat(reference, 1.0) == ("the reference's mean return (2 over 3 seeds, 2 standard errors: "
                                                 "1.15) is not clearly above random's (1)")  # margin 1.0
    assert reference_caveat(mean_std([2.0]), 1.9) == ""  # one seed: above at all
    assert reference_caveat(mean_std([2.0]), 2.0).startswith("the reference's mean return (2) is not clearly")
    assert reference_caveat(mean_std([]), 0.0) == "there is no reference return or no random return yet"
    assert reference_caveat(reference, None) == "there is no reference return or no random return yet"


def test_mean_std_hand_worked():
    """Sample std (ddof 1): [1, 2, 3, 4] → 2.5 ± √(5/3); NaN/None left out; one value has no std; none is n/a."""
    # deviations from 2.5: 1.5, 0.5, 0.5, 1.5 → squares sum to 5, / (4 − 1) → 5/3, √ → 1.29099
    result = mean_std([1, 2, 3, 4])
    assert (result.mean, result.n) == (2.5, 4) and result.std == pytest.approx(math.sqrt(5 / 3))
    assert result.format() == "2.5 ± 1.29"
    # 2 and 4: mean 3, deviations ±1 → (1 + 1) / 1 → √2
    partial = mean_std([2.0, None, math.nan, 4.0])
    assert (partial.mean, partial.n) == (3.0, 2) and partial.std == pytest.approx(math.sqrt(2.0))
    single = mean_std([5.0])
    assert single.n == 1 and math.isnan(single.std) and single.format() == "5"
    assert mean_std([None, math.nan]).format() == "n/a" and MeanStd(math.nan, math.nan, 0).n == 0


def test_relative_performance_over_seeds_hand_worked():
    """Per seed against random and the reference's mean: random −1, reference seeds 1 and 3 (mean 2, span 3);
    returns 0.5 and −0.25 → 50 % and 25 % → 37.5 ± 17.68 %."""
    assert per_seed_relative([0.5, -0.25], -1.0, [1.0, 3.0]) == pytest.approx([50.0, 25.0])
    rows = [{"mean_return": 0.5, "success_rate": 1.0, "time_to_join_s": 2.0},
            {"mean_return": -0.25, "success_rate": 0.0, "time_to_join_s": math.nan}]
    summary = summarise("camera-saev-ff", rows, 3, -1.0, [1.0, 3.0])
    rel = summary.metrics["relative_performance"]
    # deviations ±12.5 → (156.25 · 2) / 1 → √312.5 = 17.678
    assert rel.mean == pytest.approx(37.5) and rel.std == pytest.approx(17.6777, abs=1e-4)
    assert summary.metrics["success_rate"].mean == 0.5 and summary.seeds == 2 and summary.planned == 3
    assert summary.metrics["time_to_join_s"].n == 1  # the seed without a success has no time to join
    no_reference = per_seed_relative([0.5], -1.0, [])
    assert math.isnan(no_reference[0])


def test_plan_is_seed_major_with_baselines_per_group_size():
    """Autoencoders first, baselines once per K and task, training seed-major, every training followed by its
    evaluation; the thesis-task group on v0.2a, world-frame vectors and 5 s episodes, its baselines under their own key."""
    cfg = tiny_size()
    steps = plan(cfg)
    keys = [s.key for s in steps]
    assert keys[:2] == ["sae/saev", "sae/convae"]
    assert keys[2:5] == ["eval/baselines/K2/random", "eval/baselines/K2/sfm", "eval/baselines/K2/straight"]
    main_train = [s for s in steps if s.kind == "train" and s.group == "main"]
    assert [(s.seed, s.config) for s in main_train] == [(seed, c) for seed in range(2) for c in THESIS_CONFIGS]
    for i, step in enumerate(steps):
        if step.kind == "train":
            assert steps[i + 1].kind == "evaluate" and steps[i + 1].key == step.key.replace("train/", "eval/", 1)
    assert sum(s.kind == "baseline" for s in steps) == 12  # K = 2, 3, 4 and the thesis' task with K = 2
    assert {s.group for s in steps if s.kind == "train"} == {"main", "thesis-task", "humans3", "humans4", "ablation"}
    assert "eval/baselines/thesis-K2/sfm" in keys
    thesis = next(s for s in steps if s.group == "thesis-task" and s.kind == "train")
    env = train_config(cfg, thesis).env
    assert (thesis.config, env.reward_preset, env.obs_frame, env.episode_steps) == ("vector-ff", "v0.2a", "world", 300)
    assert train_config(cfg, main_train[0]).env.reward_preset == "polite"
    assert {(s.group, s.config) for s in steps if s.kind == "train" and s.group.startswith("humans")} == {
        (f"humans{k}", c) for k in (3, 4) for c in ("vector-lstm", "camera_speed-saev-ff")}
    # 2 autoencoders + 12 baselines + 2 seeds × (8 main + 1 thesis-task + 2 + 2 humans + 1 ablation) × (train + evaluate)
    assert len(steps) == 2 + 12 + 2 * 14 * 2
    vector_only = plan(cfg.replace(configs=("vector-ff",), humans=(), ablation_config=""))
    assert [s.key for s in vector_only if s.kind == "sae"] == []


def _fake_runner(calls, stop_once=None):
    """A step runner that records its calls; ``stop_once`` = [key, False] stops that step once (budget used)."""
    def run_step(step, step_dir, deadline):
        calls.append(step.key)
        if stop_once is not None and step.key == stop_once[0] and not stop_once[1]:
            stop_once[1] = True
            (step_dir / "checkpoint.pt").write_text("half")
            return None  # the budget ran out inside this step
        return {"value": len(calls)}

    return run_step


def quiet(message):
    pass


def test_runner_skips_done_steps_and_resumes_a_stopped_one(tmp_path):
    """A step stopped by the budget is left unmarked and rerun next time; finished steps are skipped."""
    steps = [Step("train", f"train/main/c/seed{i}", group="main", config="c", seed=i) for i in range(3)]
    calls, stop = [], ["train/main/c/seed1", False]
    first = run_steps(steps, tmp_path, _fake_runner(calls, stop), lambda s: {"seed": s.seed}, log=quiet)
    assert calls == ["train/main/c/seed0", "train/main/c/seed1"]
    assert first.ran == ["train/main/c/seed0"] and first.stopped_at == "train/main/c/seed1" and not first.complete
    assert read_marker(tmp_path, "train/main/c/seed0")["result"] == {"value": 1}
    assert read_marker(tmp_path, "train/main/c/seed1") is None
    second = run_steps(steps, tmp_path, _fake_runner(calls, stop), lambda s: {"seed": s.seed}, log=quiet)
    assert calls[2:] == ["train/main/c/seed1", "train/main/c/seed2"]
    assert second.skipped == ["train/main/c/seed0"] and second.ran == ["train/main/c/seed1", "train/main/c/seed2"]
    assert second.complete
    third = run_steps(steps, tmp_path, _fake_runner(calls), lambda s: {"seed": s.seed}, log=quiet)
    assert len(calls) == 4 and third.ran == [] and len(third.skipped) == 3
    # markers are whole JSON files, written through a temporary file that does not stay behind
    marker_dir = tmp_path / "train/main/c/seed2"
    assert json.loads((marker_dir / MARKER).read_text())["fingerprint"] == {"seed": 2}
    assert [p.name for p in marker_dir.iterdir()] == [MARKER]


def test_runner_stops_before_a_step_when_the_budget_is_used(tmp_path):
    """Past the deadline (or inside a step's reserve) no step starts; the outcome names where it stopped."""
    steps = [Step("sae", "sae/saev", model="saev"), Step("baseline", "eval/baselines/K2/sfm", policy="sfm")]
    calls = []
    outcome = run_steps(steps, tmp_path, _fake_runner(calls), lambda s: {}, deadline=time.monotonic() - 1.0, log=quiet)
    assert calls == [] and outcome.stopped_at == "sae/saev"
    reserve = {"sae": 0.0, "baseline": 3600.0}
    outcome = run_steps(steps, tmp_path, _fake_runner(calls), lambda s: {}, deadline=time.monotonic() + 60.0,
                        reserve_s=lambda s: reserve[s.kind], log=quiet)
    assert calls == ["sae/saev"] and outcome.stopped_at == "eval/baselines/K2/sfm"


def test_runner_in_parallel_waits_for_prerequisites(tmp_path):
    """With 2 workers an evaluation starts only after its run, a camera run only after its autoencoder; a failing
    step is raised after the others have ended, and what finished keeps its marker."""
    cfg = tiny_size().replace(configs=("vector-ff", "camera-saev-ff"), humans=(), ablation_config="")
    steps = [s for s in plan(cfg) if s.kind != "baseline"]
    log, lock, active, most = [], threading.Lock(), [0], [0]

    def run_step(step, step_dir, deadline):
        with lock:
            missing = [k for k in prerequisites(step) if read_marker(tmp_path, k) is None]
            active[0] += 1
            most[0] = max(most[0], active[0])
        time.sleep(0.02)
        with lock:
            active[0] -= 1
            log.append((step.key, missing))
        if step.key == "eval/main/camera-saev-ff/seed1":
            raise RuntimeError("boom")
        return {}

    with ThreadPoolExecutor(2) as pool, pytest.raises(RuntimeError, match="boom"):
        run_steps(steps, tmp_path, run_step, lambda s: {}, log=quiet, executor=pool, workers=2,
                  prerequisites=prerequisites)
    assert all(not missing for _, missing in log) and most[0] == 2
    assert read_marker(tmp_path, "eval/main/camera-saev-ff/seed0") is not None
    assert read_marker(tmp_path, "eval/main/camera-saev-ff/seed1") is None


def test_runner_refuses_a_marker_made_with_other_settings(tmp_path):
    """Resuming with different settings stops with a ConfigError instead of mixing results."""
    steps = [Step("train", "train/main/c/seed0", group="main", config="c", seed=0)]
    run_steps(steps, tmp_path, _fake_runner([]), lambda s: {"total_steps": 100}, log=quiet)
    message = (f"step train/main/c/seed0 in {tmp_path} was done with other settings than this study's; use another "
               f"--out, or delete {tmp_path / 'train/main/c/seed0'} to redo it")
    with pytest.raises(ConfigError, match=re.escape(message)):
        run_steps(steps, tmp_path, _fake_runner([]), lambda s: {"total_steps": 200}, log=quiet)
    # a setting the marker does not know (a field added to the code since) is not a difference
    again = run_steps(steps, tmp_path, _fake_runner([]), lambda s: {"total_steps": 100, "new_field": 1}, log=quiet)
    assert again.skipped == ["train/main/c/seed0"]


def test_config_checks_and_sizes():
    """At least 3 seeds except at the tiny size; --tiny needs --quick; unknown configurations are named."""
    with pytest.raises(ConfigError, match=re.escape(
            "StudyConfig.seeds = 2 is out of range; allowed: [3, 1000] (2 only at the tiny size)")):
        quick_size().replace(seeds=2)
    assert tiny_size().seeds == 2 and quick_size().seeds == 3 and study_size().size == "full"
    with pytest.raises(ConfigError, match=re.escape("--tiny is a variant of the quick size; pass --quick --tiny")):
        study_size(tiny=True)
    with pytest.raises(ConfigError, match=re.escape("StudyConfig.configs: 'vector-gru' is not allowed")):
        StudyConfig(configs=("vector-gru",))


def test_full_size_runs_the_presets_budgets_and_scores_final_checkpoints_on_1000_episodes(tmp_path):
    """The full study trains each configuration for its preset's steps (vector 6M; camera 3M on a CPU, 30M on CUDA)
    and scores finals; its state and report live in the repository (docs/study/state, docs/study.md)."""
    from gj_warp.ppo.presets import preset

    full = study_size(device="cpu").replace(out=str(tmp_path))
    assert (full.steps_of("vector-ff"), full.steps_of("vector-lstm")) == (6_000_000, 6_000_000)
    assert (study_size().out, study_size().results_path, study_size().figures_dir) == (
        "docs/study/state", "docs/study.md", "docs/study")
    for config in THESIS_CONFIGS:
        trained = train_config(full, Step("train", "k", group="main", config=config, seed=0))
        assert trained.total_steps == preset(config).total_steps, config
        assert trained.env.episode_steps == preset(config).env.episode_steps == 1200, config
    assert full.eval_episodes == 1000 and full.evaluate_checkpoint == "final"


def test_training_configs_follow_presets_with_study_overrides(tmp_path):
    """Full size keeps the thesis networks; camera runs use the study's encoder; the ablation's lr and minibatch."""
    full = study_size(device="cpu").replace(out=str(tmp_path))
    camera = train_config(full, Step("train", "k", group="main", config="camera-saev-lstm", seed=1))
    assert camera.net.hidden == (2048, 2048, 2048) and camera.net.lstm_size == 64 and camera.net.bias is False
    assert camera.net.encoder == str(sae_checkpoint(full, "saev")) and camera.env.camera_width == 96
    assert camera.total_steps == full.steps_of("camera-saev-lstm") == preset("camera-saev-lstm").total_steps and camera.seed == 1
    assert camera.out == str(tmp_path / "train/main/camera-saev-lstm/seed1")
    convae = train_config(full, Step("train", "k", group="humans3", config="camera-convae-ff", num_humans=3, seed=0))
    assert convae.net.encoder.endswith("convae.pt") and convae.env.num_humans == 3
    ablation = train_config(full, Step("train", "k", group="ablation", config="camera_speed-saev-ff", seed=0))
    # 256 envs × 64 steps = 16,384 samples / 256 per minibatch = 64 minibatches
    assert ablation.ppo.learning_rate == 1e-7 and ablation.ppo.num_minibatches == 64
    lstm = train_config(full, Step("train", "k", group="main", config="vector-lstm", seed=0))
    assert lstm.ppo.num_minibatches == 2 and lstm.ppo.seq_len == 64  # the preset's: 2 of 128 sequences
    assert camera.env.episode_steps == lstm.env.episode_steps == 1200 and camera.net.encoder_bf16 is False  # cpu
    assert camera.best_every == 0  # the full size scores final checkpoints: no run keeps a best.pt
    step = Step("train", "k", group="main", config="vector-ff", seed=0)
    assert train_config(full.replace(evaluate_checkpoint="best"), step).best_every == 20  # the preset's
    assert train_config(full.replace(best_every=5, evaluate_checkpoint="best"), step).best_every == 5
    assert train_config(full.replace(best_every=5), step).best_every == 0  # unused
    vector = train_config(quick_size(), Step("train", "k", group="main", config="vector-ff", seed=0))
    assert vector.net.hidden == (64, 64) and vector.ppo.learning_rate == 1e-3 and vector.env.num_envs == 32
    assert vector.ppo.truncation_bootstrap == camera.ppo.truncation_bootstrap == "final_obs"  # the presets'
    cheaper = train_config(full.replace(camera_truncation_bootstrap="current_value"),
                           Step("train", "k", group="main", config="camera_speed-saev-ff", seed=0))
    assert cheaper.ppo.truncation_bootstrap == "current_value"
    assert (vector.ppo.gamma, camera.ppo.gamma) == (0.99, 0.99)  # the presets' unless the study sets one
    discounted = train_config(full.replace(gamma=0.995), Step("train", "k", group="main", config="vector-ff", seed=0))
    assert discounted.ppo.gamma == 0.995
    assert vector.env.obs_frame == "robot" and vector.env.reward_preset == "polite"  # the default task
    thesis = train_config(full.replace(reward_preset="v0.2a", obs_frame="world", episode_steps=300),
                          Step("train", "k", group="main", config="vector-lstm", seed=0))
    assert (thesis.env.reward_preset, thesis.env.obs_frame, thesis.env.episode_steps) == ("v0.2a", "world", 300)


def test_training_step_resumes_its_checkpoint_or_starts_over(tmp_path, monkeypatch):
    """A run folder without checkpoint.pt (killed before its first) is started over (overwrite); one with it resumes."""
    import gj_warp.ppo.trainer as trainer_module

    seen = []
    monkeypatch.setattr(trainer_module, "train", lambda cfg: seen.append(cfg) or trainer_module.TrainResult(
        Path(cfg.out), 0, 0, False, 0.0))
    cfg = quick_size().replace(out=str(tmp_path))
    step = Step("train", "k", group="main", config="vector-ff", seed=0)
    run = Path(train_config(cfg, step).out)
    run.mkdir(parents=True)
    (run / "metrics.jsonl").write_text("{}\n")
    run_training_step(cfg, step, math.inf)
    (run / "checkpoint.pt").write_bytes(b"")
    run_training_step(cfg, step, math.inf)
    assert [(c.resume, c.overwrite) for c in seen] == [("", True), (str(run), False)]


def _load_script():
    import gj_warp.cli.study  # scripts/study.py is a shim over it

    return gj_warp.cli.study


def test_study_quick_tiny_end_to_end(tmp_path):
    """scripts/study.py --quick --tiny runs every step on the CPU, writes the tables, figures, video and logs,
    and a second invocation skips everything."""
    from gj_warp.episodes import read_episodes

    repo_results = REPO / "RESULTS.md"
    out, results, figures = tmp_path / "study", tmp_path / "RESULTS.md", tmp_path / "figures"
    args = ["--quick", "--tiny", "--out", str(out), "--results-path", str(results), "--figures-dir", str(figures)]
    script = _load_script()
    script.main(args)

    text = results.read_text()
    for section in ("overview", "main", "humans", "ablation", "trajectories", "sae"):
        assert f"<!-- BEGIN study-tiny-{section} -->" in text
    main = text.split("<!-- BEGIN study-tiny-main -->")[1].split("<!-- END study-tiny-main -->")[0]
    for name in (*THESIS_CONFIGS, "random", "sfm", "straight"):
        assert main.count(f"| {name} |") == 2, name  # one row in the random-episode and one in the demo table
    assert "| camera-saev-lstm | 2/2 |" in main and "| 56.5 |" in main and "| 63.7 |" in main
    assert "Steps done: 70 of 70" in text and "K = 3" in text and "K = 4" in text
    assert "SAEV tracking error" in text and "(original lr/batch)" in text
    for name in ("trajectories.png", "learned_vs_sfm.mp4", "saev_feature_points.png", "curves-main.png"):
        assert (figures / name).stat().st_size > 1000, name
    for config in THESIS_CONFIGS:
        assert (figures / "curves" / f"main-{config}.png").is_file()
    demo = read_episodes(out / "eval/main/camera_speed-saev-lstm/seed1/demo_starts.mcap")
    assert {e.env_id for e in demo} == set(range(8))
    assert (out / "eval/baselines/K4/sfm/random_episodes.mcap").is_file()
    # the report went to --results-path only (others may write the repository's RESULTS.md meanwhile)
    assert not repo_results.exists() or "study-tiny" not in repo_results.read_text()

    mtime = (out / "train/main/vector-ff/seed0/checkpoint.pt").stat().st_mtime_ns
    script.main(args)  # everything is done: nothing is trained again, the report is rewritten
    assert (out / "train/main/vector-ff/seed0/checkpoint.pt").stat().st_mtime_ns == mtime
    lines = (out / "invocations.jsonl").read_text().splitlines()
    assert [json.loads(line)["ran"] for line in lines] == [70, 0]

    moved = tmp_path / "moved"  # a study folder copied elsewhere (another machine) resumes: camera runs'
    out.rename(moved)           # encoder paths name the old folder
    script.main([a if a != str(out) else str(moved) for a in args])
    assert json.loads((moved / "invocations.jsonl").read_text().splitlines()[-1])["ran"] == 0

    # the committed state on a fresh tree, as gpu_study.sh packs it (no checkpoints but the study's SAEV, no random
    # episodes' logs), from a lease that ended between a ConvAE run's training and its evaluation
    committed = tmp_path / "committed"
    for path in moved.rglob("*"):
        keep = path.is_file() and (path.suffix != ".pt" or path.match("sae/saev/saev.pt"))
        if keep and path.name != "random_episodes.mcap":
            (committed / path.relative_to(moved)).parent.mkdir(parents=True, exist_ok=True)
            (committed / path.relative_to(moved)).write_bytes(path.read_bytes())
    (committed / "eval/main/camera-convae-ff/seed1" / MARKER).unlink()
    script.main([a if a != str(out) else str(committed) for a in args])
    forgotten = [json.loads(line)["key"] for line in (committed / "forgotten.jsonl").read_text().splitlines()]
    assert forgotten == ["train/main/camera-convae-ff/seed1", "sae/convae"]  # the run's weights, then the ConvAE's
    assert json.loads((committed / "invocations.jsonl").read_text().splitlines()[-1])["ran"] == 3
    assert "Steps done: 70 of 70" in results.read_text()


def _write_evaluations(out: Path, results: dict) -> None:
    """Evaluation markers as the study writes them: {(key, seed or None): evaluation row} → done.json."""
    for (key, seed), row in results.items():
        path = out / key / (f"seed{seed}" if seed is not None else "") / MARKER
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"result": {"random": row, "demo": row}, "wall_s": 30.0}))


def test_best_learned_joins_most_often_then_has_the_higher_return(tmp_path):
    """The figure's policy: highest mean success over seeds beats a higher return; the seed by the same order."""
    from gj_warp.study.trajectories import best_learned

    cfg = tiny_size().replace(out=str(tmp_path), configs=("vector-ff", "camera-saev-lstm"), humans=(),
                              ablation_config="")
    results = {("eval/main/vector-ff", 0): (0.5, -1.5), ("eval/main/vector-ff", 1): (0.75, -2.0),
               ("eval/main/camera-saev-lstm", 0): (0.0, -0.8),  # higher returns, no joins
               ("eval/main/camera-saev-lstm", 1): (0.0, -0.7)}
    _write_evaluations(tmp_path, {k: {"success_rate": s, "mean_return": r} for k, (s, r) in results.items()})
    assert best_learned(cfg) == ("vector-ff", 1)  # seed 1 joined more often, despite its lower return


def test_report_caveats_a_reference_that_did_not_learn_and_policies_that_never_joined(tmp_path):
    """Reference returns [-1.6, -1.7] (2·SE = 0.1) vs random -1.72: caveat in main and ablation, target not measurable;
    the intrusion target names the configuration that never joined."""
    from gj_warp.study.report import ablation_markdown, group_markdown, targets_markdown

    cfg = tiny_size().replace(out=str(tmp_path), seeds=2, configs=("vector-lstm", "camera_speed-saev-ff"),
                              humans=(), ablation_config="camera_speed-saev-ff")
    def row(joined, ret, steps):
        return {"success_rate": joined, "mean_return": ret, "intrusion_steps": steps}

    runs = {(f"eval/{group}/{config}", seed): row(joined, ret, steps)
            for group, config, joined, returns, steps in (
                ("main", "vector-lstm", 0.5, (-1.6, -1.7), 3.0),
                ("main", "camera_speed-saev-ff", 0.0, (-1.0, -1.1), 0.0),
                ("ablation", "camera_speed-saev-ff", 0.0, (-1.2, -1.3), 0.0)) for seed, ret in enumerate(returns)}
    baselines = {(f"eval/baselines/K2/{p}", None): row(joined, ret, steps)
                 for p, joined, ret, steps in (("random", 0.0, -1.72, 0.0), ("sfm", 0.5, -0.2, 6.0),
                                               ("straight", 1.0, -1.1, 13.0))}
    _write_evaluations(tmp_path, {**runs, **baselines})
    caveat = ("**Relative performance means nothing here:** the reference's mean return (-1.65 over 2 seeds, "
              "2 standard errors: 0.1) is not clearly above random's (-1.72).")
    assert "\n".join(group_markdown(cfg, study_groups(cfg)["main"])).count(caveat) == 2  # random and demo
    assert ablation_markdown(cfg).count(caveat) == 2
    target, intrusions = targets_markdown(cfg, spent_s=0.0)[:2]
    assert intrusions == ("- every learned configuration has fewer personal-space intrusion steps than straight (13): "
                          "**met** (camera_speed-saev-ff never joined, so fewer says little there).")
    assert target.startswith("- camera_speed+SAEV reaches ≥ 90 % relative performance: **not measurable**, the "
                             "reference's mean return (-1.65 over 2 seeds")


def test_learning_and_time_targets_say_met_missed_or_not_yet_measured_from_the_steps_done(tmp_path):
    """Hand-made partial state (straight 10 intrusion steps, sfm return 0): a configuration with no evaluated seed is
    not yet measured, one passing on 1 of 2 seeds is met so far only, one failing a seed is missed with its numbers;
    the 60-minute budget is not yet measured while steps are left, missed once over it."""
    from gj_warp.study.targets import learning_targets_markdown, time_target_markdown

    cfg = tiny_size().replace(out=str(tmp_path), configs=("vector-ff", "vector-lstm", "camera-saev-ff"), humans=(),
                              ablation_config="", thesis_task_configs=())

    def row(joined, ret, steps):
        return {"success_rate": joined, "mean_return": ret, "intrusion_steps": steps}

    _write_evaluations(tmp_path, {
        ("eval/main/vector-ff", 0): row(1.0, 1.5, 2.0),
        ("eval/main/vector-lstm", 0): row(1.0, 1.2, 3.0), ("eval/main/vector-lstm", 1): row(0.9, 1.2, 11.0),
        ("eval/baselines/K2/random", None): row(0.0, -1.0, 0.0), ("eval/baselines/K2/sfm", None): row(1.0, 0.0, 15.0),
        ("eval/baselines/K2/straight", None): row(1.0, 0.5, 10.0)})
    lines = learning_targets_markdown(cfg)
    bar = "(≥ 95 % success on each seed, fewer intrusion steps than straight (10) and a return above sfm's (0))"
    assert lines == [
        f"- main, vector-ff learns {bar}: met on the 1 of 2 seeds evaluated so far, **not yet measured** on the rest.",
        f"- main, vector-lstm learns {bar}: **missed** on 1 of 2 evaluated seeds (success 90.0 %, 11 intrusion steps).",
        f"- main, camera-saev-ff learns {bar}: **not yet measured**."]
    assert time_target_markdown(cfg, held_s=600.0).startswith(
        "- the full study needs ≤ 60 minutes of one GPU: **not yet measured** (10.0 min held so far")
    assert time_target_markdown(cfg, held_s=3700.0).startswith(
        "- the full study needs ≤ 60 minutes of one GPU: **missed** (61.7 min held so far, with steps left")


def test_fingerprints_name_the_studys_own_encoder_relative_to_its_folder():
    """A camera run's fingerprint is the same wherever the study lies; other settings and encoders stay as they are."""
    from gj_warp.study.runner import step_fingerprint

    step = Step("train", "k", group="main", config="camera-convae-ff", seed=0)
    here, there = (step_fingerprint(tiny_size().replace(out=out), step) for out in ("runs/a", "/x/b"))
    assert here == there and here["train"]["net"]["encoder"] == "sae/convae/convae.pt"
    vector = step_fingerprint(tiny_size().replace(out="runs/a"), Step("train", "k", config="vector-ff", seed=0))
    assert vector["train"]["net"]["encoder"] == train_config(tiny_size(), Step("train", "k", config="vector-ff",
                                                                                 seed=0)).net.encoder


def test_whole_steps_reserves_each_training_run_its_configurations_measured_time(tmp_path):
    """With whole_steps, a run's reserve is its configuration's mean training time (else the longest run done), so
    the last call of a lease starts no run it cannot finish; without it, training runs need no reserve."""
    from gj_warp.study.runner import step_reserve, training_estimates

    cfg = tiny_size().replace(out=str(tmp_path), whole_steps=True, configs=("vector-ff", "camera-saev-lstm"))
    for key, seconds in (("train/main/vector-ff/seed0", 30.0), ("train/main/vector-ff/seed1", 50.0),
                         ("train/main/camera-saev-lstm/seed0", 400.0)):
        (tmp_path / key).mkdir(parents=True)
        (tmp_path / key / MARKER).write_text(json.dumps({"result": {"train_wall_s": seconds}, "wall_s": seconds}))
    estimates = training_estimates(cfg, plan(cfg))
    ff = Step("train", "k", group="main", config="vector-ff", seed=1)
    other = Step("train", "k", group="humans3", config="vector-lstm", seed=0)
    assert step_reserve(cfg, ff, estimates) == 40.0 and step_reserve(cfg, other, estimates) == 400.0
    assert step_reserve(cfg.replace(whole_steps=False), ff, estimates) == 0.0
